"""Batched plant (twin.plant.batch) against single Twin runs, and the batch controller contract."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import BatchANNIBOCC, make_controller, make_reference
from controllers.errors import ConstraintBreach
from twin.plant.batch import BatchTwin, run_batch_closed_loop
from twin.plant.params import PRESETS
from twin.plant.twin import Twin

PAPER = PRESETS["paper"]
X0 = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, -0.02, 0.0, 0.0], [0.0, 0.03, 0.1, -0.05]])


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
def test_open_loop_batch_equals_single_twins(preset: str) -> None:
    """Random commands (gear slack hitting both walls, saturation on quanser-heli)."""
    rng = np.random.default_rng(3)
    n = len(X0)
    u = rng.normal(0.0, 40.0, size=(400, n, 2))
    with BatchTwin(preset, n, nthread=0) as bt:
        bt.reset(X0)
        singles = [Twin(preset) for _ in range(n)]
        for tw, x in zip(singles, X0, strict=False):
            tw.reset(*x)
        for k in range(len(u)):
            xb = bt.step(u[k])
            for i, tw in enumerate(singles):
                tw.step(u[k, i])
                np.testing.assert_allclose(xb[i], tw.state, rtol=0, atol=1e-9)
                np.testing.assert_allclose(bt.tau[i], tw.tau, rtol=0, atol=1e-9)


def test_closed_loop_batch_equals_single_annibocc_runs() -> None:
    n = len(X0)
    ref = make_reference("paper")
    with BatchTwin(PAPER, n, nthread=2) as bt:
        bt.reset(X0)
        ctl = BatchANNIBOCC(PAPER.model(), PAPER.control_period, n, rbf_input="normalised")
        res = run_batch_closed_loop(ctl, bt, ref, 1.0)
    for i in range(n):
        tw = Twin(PAPER)
        tw.reset(*X0[i])
        single = make_controller("annibocc", PAPER.model(), PAPER.control_period,
                                 rbf_input="normalised")
        for k in range(len(res.t)):
            x = tw.state
            np.testing.assert_allclose(res.state[k, i], x, rtol=0, atol=1e-9)
            out = single.compute(k * PAPER.control_period, x, ref(k * PAPER.control_period))
            np.testing.assert_allclose(res.u_d[k, i], out.u_d, rtol=1e-9, atol=1e-9)
            tw.step(out.u_d)


def test_batch_rejects_bad_commands_and_names_breaching_rig() -> None:
    with BatchTwin(PAPER, 2, nthread=0) as bt:
        before = bt.state
        with pytest.raises(ValueError):
            bt.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
        with pytest.raises(ValueError):
            bt.step(np.zeros((3, 2)))
        np.testing.assert_array_equal(bt.state, before)
        bt.reset(np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0]]))
        ctl = BatchANNIBOCC(PAPER.model(), PAPER.control_period, 2)
        with pytest.raises(ConstraintBreach) as info:
            run_batch_closed_loop(ctl, bt, make_reference("paper"), 0.01)
        assert info.value.rig == 1 and info.value.axis == 1


def _run_batch_and_singles(backend: str, steps: int = 40):
    """A batch of 3 rigs on ``backend`` and 3 numpy single rigs, fed the same states."""
    from controllers.annibocc import ANNIBOCC
    from controllers.base import Reference

    model, dt, n = PAPER.model(), PAPER.control_period, 3
    rng = np.random.default_rng(5)
    w0 = rng.normal(size=(150, 2))
    kw = {"rbf_input": "normalised", "k_a": 0.3, "initial_weights": w0}
    batch = BatchANNIBOCC(model, dt, n, backend=backend, **kw)
    singles = [ANNIBOCC(model, dt, backend="numpy", **kw) for _ in range(n)]
    u_batch, u_single = [], []
    for k in range(steps):
        ref = Reference(np.array([0.01, -0.02]) * k * dt, np.array([0.01, -0.02]),
                        np.zeros(2))
        x = np.concatenate([ref.y_d + rng.uniform(-0.05, 0.05, (n, 2)),
                            rng.uniform(-0.1, 0.1, (n, 2))], axis=1)
        out = batch.compute(k * dt, x, ref)
        u_batch.append(out.u_d.copy())
        u_single.append([c.compute(k * dt, x[i], ref).u_d for i, c in enumerate(singles)])
    return batch, singles, out, np.array(u_batch), np.array(u_single)


def test_numpy_batch_matches_single_rigs() -> None:
    batch, singles, out, u_batch, u_single = _run_batch_and_singles("numpy")
    np.testing.assert_allclose(u_batch, u_single, rtol=1e-12, atol=1e-12)
    for i, s in enumerate(singles):
        np.testing.assert_allclose(batch.weights[i], s.weights, rtol=1e-12, atol=1e-12)
    assert np.abs(batch.weights - singles[0].weights).max() > 0   # the rigs adapted apart
    w = batch.weights.reshape(len(singles), -1)
    np.testing.assert_allclose(out.diagnostics["w_norm"], np.sqrt((w * w).sum(axis=1)),
                               rtol=1e-12)
    with pytest.raises(ValueError):
        BatchANNIBOCC(PAPER.model(), PAPER.control_period, 2, backend="fortran")


def test_numba_batch_equals_numpy_batch() -> None:
    """The compiled batch path (the ``fast`` extra) against the numpy batch, step by step."""
    pytest.importorskip("numba")
    fast = _run_batch_and_singles("numba")
    slow = _run_batch_and_singles("numpy")
    np.testing.assert_allclose(fast[3], slow[3], rtol=1e-12, atol=1e-12)
    # The compiled step runs libm's exp and an ordered sum, numpy its SIMD exp and BLAS: the
    # same law to round-off (bit for bit within each backend: test_controllers_one_step).
    np.testing.assert_allclose(fast[0].weights, slow[0].weights, rtol=1e-12, atol=1e-12)


def _rigs_with_own_parameters() -> list:
    """Three quanser-heli rigs: nominal, heavier with a wider gear slack, lighter and stiffer."""
    q = PRESETS["quanser-heli"]
    return [q, q.replace(m=q.m * 1.15, Jp=q.Jp * 0.9, kappa=0.7, B1=0.3, B2=-0.35),
            q.replace(m=q.m * 0.85, Kpp=q.Kpp * 1.2, Dy=q.Dy * 0.8, kappa=0.9, B1=0.1, B2=-0.1)]


def test_rigs_with_their_own_parameters_and_gear_slack_equal_single_twins() -> None:
    """Per-rig plant constants and backlash; quantised encoders; bit for bit, every step."""
    rigs = _rigs_with_own_parameters()
    rng = np.random.default_rng(11)
    u = rng.normal(0.0, 8.0, size=(300, len(rigs), 2))
    with BatchTwin(rigs, nthread=2) as bt:
        assert bt.n_rigs == 3
        bt.reset(X0)
        singles = [Twin(p) for p in rigs]
        for tw, x in zip(singles, X0, strict=True):
            tw.reset(*x)
        for k in range(len(u)):
            xb = bt.step(u[k])
            meas, tau = bt.measured, bt.tau
            for i, tw in enumerate(singles):
                tw.step(u[k, i])
                np.testing.assert_array_equal(xb[i], tw.state)
                np.testing.assert_array_equal(meas[i], tw.measured)
                np.testing.assert_array_equal(tau[i], tw.tau)
    # the rigs really differ: the same commands give different trajectories
    assert np.ptp(xb[:, 0]) > 1e-3


def test_stepping_a_subset_leaves_the_other_rigs_untouched() -> None:
    rigs = _rigs_with_own_parameters()
    with BatchTwin(rigs, nthread=0) as bt:
        bt.reset(X0)
        tw = Twin(rigs[2])
        tw.reset(*X0[2])
        frozen = bt.state[:2]
        u = np.tile([6.0, -3.0], (3, 1))
        for _ in range(50):
            bt.step(u, ids=np.array([2]))
            tw.step(u[2])
        np.testing.assert_array_equal(bt.state[:2], frozen)
        np.testing.assert_array_equal(bt.state[2], tw.state)
        np.testing.assert_array_equal(bt.times, [0.0, 0.0, tw.time])


def test_an_unstable_rig_is_named_and_the_others_step_on() -> None:
    from twin.plant.batch import BatchUnstable

    with BatchTwin(PAPER, 3, nthread=0) as bt:
        with pytest.raises(ValueError):
            bt.reset(np.full(4, np.nan))
        bt.reset()
        bt._batch.bind("qvel")[1, 0] = np.nan   # rig 1 blows up between two steps
        tw = Twin(PAPER)
        with pytest.raises(BatchUnstable) as info:
            bt.step(np.full((3, 2), 5.0))
        assert info.value.rigs.tolist() == [1]
        tw.step([5.0, 5.0])
        for i in (0, 2):
            np.testing.assert_array_equal(bt.state[i], tw.state)


@pytest.mark.parametrize("preset", ["paper", "quanser-aero"])
def test_a_blown_up_rig_stays_failed_until_that_rig_is_reset(preset: str) -> None:
    """MuJoCo resets a rig's data on a bad value and counts a repeated warning as 1 again:
    a second blow-up of the same rig went unreported and the rig stepped on from zero. The
    failure is latched per rig (as Twin's), the rig is not stepped while it is, and the
    other rigs step on as single twins until ``reset(ids=...)`` sets it anew."""
    from twin.plant.batch import BatchUnstable

    u = np.full((3, 2), 0.5)
    with BatchTwin(preset, 3, nthread=0) as bt:
        bt.reset()
        tw = Twin(preset)
        tw.reset()
        qvel = bt._batch.bind("qvel")
        for k in range(4):
            if k < 2:
                qvel[1, 0] = np.inf                 # rig 1 blows up, twice in a row
            with pytest.raises(BatchUnstable, match="BADQVEL") as info:
                bt.step(u)
            assert info.value.rigs.tolist() == [1]
            assert ("not reset since" in info.value.reasons[0]) == (k > 0)
            if k == 1:
                left = bt.state[1], bt.times[1]
            tw.step(u[0])
            for i in (0, 2):
                np.testing.assert_array_equal(bt.state[i], tw.state)
        np.testing.assert_array_equal(bt.state[1], left[0])   # not stepped on
        assert bt.times[1] == left[1]
        bt.step(u, ids=np.array([0, 2]))            # the others, without it: no error
        bt.reset(ids=np.array([1]))
        bt.step(u)
        assert np.isfinite(bt.state).all() and bt.times[1] > 0.0
        qvel[1, 0] = np.inf                         # a new blow-up after the reset is seen
        with pytest.raises(BatchUnstable, match="BADQVEL") as info:
            bt.step(u)
        assert "not reset since" not in info.value.reasons[0]


def test_batch_rejects_mixed_timing_and_bad_sizes() -> None:
    from twin.errors import TimingError

    with pytest.raises(TimingError):
        BatchTwin([PAPER, PAPER.replace(physics_substeps=2)])
    with pytest.raises(ValueError):
        BatchTwin([PAPER, PAPER], n_rigs=3)
    with pytest.raises(ValueError):
        BatchTwin(PAPER, 0)


def _sensor_rigs() -> list:
    """Rigs whose sensors differ: exact (paper), quanser-heli's encoders with a rate filter,
    and encoders on pitch only without a filter (one channel exact, one quantised)."""
    q = PRESETS["quanser-heli"]
    return [PAPER, q, q.replace(encoder_counts_yaw=None, rate_filter_rad_s=None)]


def test_the_sensor_model_is_one_function_for_one_channel_and_for_many() -> None:
    """twin.plant.sensor on one channel's Python floats (Twin) and on (N, 2) arrays
    (BatchTwin) gives the same floats, zero signs included, and rounds half to even."""
    from twin.plant import sensor

    rng = np.random.default_rng(7)
    res = np.array([[0.0, 0.0], [0.01, 0.002], [0.005, 0.0]])
    gain = np.array([[1.0], [0.4], [1.0]])
    x = rng.normal(0.0, 0.3, size=(20, 3, 4))
    x[3, 1, 0] = -0.004    # reads -0 counts: +0.0, as an integer count
    angles, rates = sensor.first_report(x[0, :, :2], x[0, :, 2:], res)
    single = [[sensor.first_report(float(x[0, i, ch]), float(x[0, i, 2 + ch]),
                                   float(res[i, ch])) for ch in (0, 1)] for i in range(3)]
    for k in range(1, len(x)):
        angles, rates = sensor.next_report(x[k, :, :2], x[k, :, 2:], angles, rates, res,
                                           gain, 1e-3)
        single = [[sensor.next_report(float(x[k, i, ch]), float(x[k, i, 2 + ch]),
                                      *single[i][ch], float(res[i, ch]), float(gain[i, 0]),
                                      1e-3) for ch in (0, 1)] for i in range(3)]
        rows = np.concatenate((angles, rates), axis=1)
        one = np.array([[s[0][0], s[1][0], s[0][1], s[1][1]] for s in single])
        np.testing.assert_array_equal(rows.view(np.int64), one.view(np.int64))
    np.testing.assert_array_equal(rows[0], x[-1, 0])          # no encoder: the true state
    np.testing.assert_array_equal(rows[2, [1, 3]], x[-1, 2, [1, 3]])
    halves = np.array([0.025, -0.015, 0.035, -0.004])
    assert sensor.quantise(halves, 0.01).tolist() == [0.02, -0.02, 0.04, 0.0]
    assert [sensor.quantise(float(v), 0.01) for v in halves] == [0.02, -0.02, 0.04, 0.0]
    assert np.signbit(sensor.quantise(halves, 0.01)).tolist() == [False, True, False, False]


def test_rigs_with_their_own_sensors_report_as_single_twins_bit_for_bit() -> None:
    """Measured states, a subset step, snapshot and restore: batch = single Twins."""
    rigs = _sensor_rigs()
    rng = np.random.default_rng(13)
    u = rng.normal(0.0, 6.0, size=(200, len(rigs), 2))
    with BatchTwin(rigs, nthread=0) as bt:
        bt.reset(X0)
        singles = [Twin(p) for p in rigs]
        for tw, x in zip(singles, X0, strict=True):
            tw.reset(*x)
        np.testing.assert_array_equal(bt.measured, [tw.measured for tw in singles])
        for k in range(len(u)):
            ids = np.array([0, 2]) if k % 7 == 3 else None
            bt.step(u[k], ids=ids)
            for i, tw in enumerate(singles):
                if ids is None or i in ids:
                    tw.step(u[k, i])
            meas = bt.measured
            single = np.array([tw.measured for tw in singles])
            # bit for bit, the sign of a zero reading included
            np.testing.assert_array_equal(meas.view(np.int64), single.view(np.int64))
            for tw in singles:
                np.testing.assert_array_equal(tw.sample()[3], tw.measured)
        snap = singles[1].get_state()
        before = [singles[1].measured]
        for k in range(5):
            singles[1].step(u[k, 1])
            before.append(singles[1].measured)
        singles[1].set_state(snap)
        again = [singles[1].measured]
        for k in range(5):
            singles[1].step(u[k, 1])
            again.append(singles[1].measured)
        np.testing.assert_array_equal(np.array(again), np.array(before))
    assert not np.array_equal(meas[1], bt.state[1])           # the encoders do quantise
