"""The Twin's stepping contract: typed errors, timing, determinism, sensors, saturation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import qmc

from twin import NonFiniteCommand, SimulationUnstable, TimingError, Twin
from twin.plant.params import PRESETS


def test_contract_accessors():
    tw = Twin("paper")
    state = tw.reset(theta=0.1, psi=-0.2, theta_dot=0.3, psi_dot=0.4)
    np.testing.assert_allclose(state, [0.1, -0.2, 0.3, 0.4])
    assert tw.time == 0.0 and tw.steps == 0
    tw.step([70.0, 1.0])
    assert tw.time == pytest.approx(tw.control_period)
    assert tw.model is not None and tw.data is not None
    assert tw.state.shape == (4,) and tw.measured.shape == (4,) and tw.tau.shape == (2,)


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [-np.inf, np.nan]])
def test_non_finite_command_raises_and_leaves_state(bad):
    tw = Twin("paper")
    tw.reset(theta=0.05)
    tw.step([60.0, 0.0])
    before = (tw.state.copy(), tw.time, tw.tau.copy(), tw.data.qpos.copy())
    with pytest.raises(NonFiniteCommand):
        tw.step(bad)
    np.testing.assert_array_equal(tw.state, before[0])
    assert tw.time == before[1]
    np.testing.assert_array_equal(tw.tau, before[2])
    np.testing.assert_array_equal(tw.data.qpos, before[3])


def test_control_period_must_be_whole_multiple_of_timestep():
    with pytest.raises(TimingError, match="whole multiple"):
        Twin("paper", control_period=0.0015)
    tw = Twin("paper", control_period=0.005)
    assert tw.n_substeps == 5
    tw.step([0.0, 0.0])
    assert tw.time == pytest.approx(0.005)


def test_same_inputs_give_identical_trajectory():
    def run(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        tw = Twin("quanser-heli")
        tw.reset(theta=-0.3)
        out = []
        for _ in range(500):
            tw.step(rng.uniform(-24, 24, 2))
            out.append(np.concatenate((tw.state, tw.measured, tw.tau)))
        return np.array(out)

    a, b = run(7), run(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(8))


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
@pytest.mark.parametrize("backlash", [True, False])
def test_no_warnings_under_quasi_random_controls(params, backlash):
    """Sobol controls across the voltage range (+-150 V where the preset is unlimited)."""
    tw = Twin(params, backlash=backlash)
    vmax = np.where(np.isfinite(tw.params.voltage_limits), tw.params.voltage_limits, 150.0)
    u = qmc.scale(qmc.Sobol(d=2, seed=5).random(1024), -vmax, vmax)
    for uk in np.repeat(u, 3, axis=0):  # hold each for 3 periods
        tw.step(uk)  # raises SimulationUnstable on any new MuJoCo warning
    assert np.all(np.isfinite(tw.state))
    if np.isfinite(tw.params.voltage_limits).all():
        assert np.all(np.abs(tw.tau) <= tw.params.voltage_limits + 1e-12)


def test_warning_raises_typed_error():
    tw = Twin("paper", backlash=False)
    tw.data.qvel[:] = 1e200  # an absurd state makes MuJoCo warn
    with pytest.raises(SimulationUnstable):
        tw.step([0.0, 0.0])


def test_saturation_and_encoder_quantisation():
    tw = Twin("quanser-heli", backlash=False)
    tw.reset(theta=0.123456, psi=-0.654321)
    res = tw.params.encoder_resolution
    np.testing.assert_allclose(tw.measured[:2] / res, np.round(tw.measured[:2] / res), atol=1e-9)
    assert np.all(np.abs(tw.measured[:2] - tw.state[:2]) <= res / 2 + 1e-15)
    tw.step([100.0, -100.0])
    np.testing.assert_array_equal(tw.tau, [24.0, -15.0])
    exact = Twin("paper")
    exact.reset(theta=0.123456)
    np.testing.assert_array_equal(exact.measured, exact.state)


def test_gravity_feedforward_holds_level_pitch():
    p = PRESETS["paper"]
    tw = Twin(p, backlash=False)
    for _ in range(1000):
        tw.step([p.model().gravity_voltage(0.0), 0.0])
    # balancing mgL exactly leaves only the yaw coupling through Kyp
    assert abs(tw.state[0]) < 1e-9


def _trajectory(tw: Twin, u: np.ndarray) -> np.ndarray:
    out = []
    for uk in u:
        tw.step(uk)
        out.append(np.concatenate((tw.state, tw.measured, tw.tau, tw.gear_position,
                                   [tw.time, tw.steps])))
    return np.array(out)


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_set_state_of_get_state_repeats_the_trajectory_bit_exactly(params, rng):
    """The snapshot holds everything a step depends on: gear slack, filters, warm start."""
    tw = Twin(params)
    vmax = np.minimum(tw.params.voltage_limits, 120.0)
    u = rng.uniform(-vmax, vmax, (600, 2))   # the gear slack hits both walls
    _trajectory(tw, u[:300])
    snap = tw.get_state()
    assert tw.gear_position is not None and np.any(tw.gear_position != tw.u_d * tw.params.kappa)
    first = _trajectory(tw, u[300:])
    tw.reset(theta=0.2)                      # elsewhere, then back
    tw.set_state(snap)
    np.testing.assert_array_equal(_trajectory(tw, u[300:]), first)
    other = Twin(params)                     # a second twin continues the same way
    other.set_state(snap)
    np.testing.assert_array_equal(_trajectory(other, u[300:]), first)


def test_set_state_refuses_a_state_of_another_structure():
    snap = Twin("paper", backlash=True).get_state()
    with pytest.raises(ValueError, match="backlash=off"):
        Twin("paper", backlash=False).set_state(snap)
    with pytest.raises(ValueError):
        snap.physics[0] = 1.0                # a snapshot cannot be edited in place


@pytest.mark.parametrize("params", ["paper", "quanser-aero"])
def test_sample_time_is_mujoco_time_bit_for_bit(params, rng):
    """``sample`` keeps MuJoCo's time as a Python float (it adds what mj_step adds); it stays
    ``data.time`` exactly through steps, a reset, a restored snapshot and a warning (after
    which MuJoCo has reset the data)."""
    tw = Twin(params)
    vmax = np.minimum(tw.params.voltage_limits, 10.0)

    def run(n: int) -> None:
        for uk in rng.uniform(-vmax, vmax, (n, 2)):
            tw.step(uk)
            assert tw.sample()[1] == tw.data.time

    run(700)
    snap = tw.get_state()
    run(50)
    tw.reset(theta=0.1)
    assert tw.sample()[1] == tw.data.time == 0.0
    run(20)
    tw.set_state(snap)
    assert tw.sample()[1] == tw.data.time == snap.physics[0]
    run(20)
    tw.data.qvel[:] = 1e200   # MuJoCo warns and resets the data (its time too)
    with pytest.raises(SimulationUnstable):
        tw.step([0.0, 0.0])
    assert tw.sample()[1] == tw.data.time < snap.physics[0]
    tw.set_state(snap)   # a failed twin steps again only from a state set anew
    run(5)



@pytest.mark.parametrize("preset", ["paper", "quanser-aero"])
def test_a_blown_up_twin_keeps_raising_until_it_is_reset(preset) -> None:
    """MuJoCo resets its data on a bad value and counts a repeated warning as 1 again: a
    second blow-up went unreported, and the twin stepped on from zero as if nothing had
    happened. The failure is latched until reset() or set_state()."""
    tw = Twin(preset)
    tw.reset()
    for _ in range(3):
        tw.data.qvel[0] = np.inf
        with pytest.raises(SimulationUnstable, match="BADQVEL"):
            tw.step([0.5, 0.5])
    with pytest.raises(SimulationUnstable, match="not reset since"):
        tw.step([0.5, 0.5])            # nothing bad this step: still the latched failure
    tw.reset()
    before = tw.data.time
    tw.step([0.5, 0.5])
    assert tw.data.time > before and np.isfinite(tw.state).all()
    tw.data.qvel[0] = np.inf           # and a new blow-up after the reset is seen
    with pytest.raises(SimulationUnstable, match="BADQVEL"):
        tw.step([0.5, 0.5])
