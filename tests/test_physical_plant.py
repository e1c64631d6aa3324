"""The physical structure: rigid beam, rotors on hinges, DC motors, thrust and drag ~ w|w|.

Its qacc is held against an independent Lagrangian of the beam and two spinning rotors
(twin/plant/validation.py), its batched form against single twins bit for bit, and its
rotors against the steady state of twin/plant/rotors.py and the signs of a real AERO
(../shared/data/aero/PROVENANCE.md: both rotors raise pitch, the main rotor turns yaw
negative and the tail rotor positive).
"""

from __future__ import annotations

import numpy as np
import pytest
from _support import step_batch_and_twins

from twin import Twin
from twin.plant.batch import BatchTwin
from twin.plant.params import PRESETS, HeliParams, ParameterError
from twin.plant.rotors import steady_speed
from twin.plant.validation import physical_qacc_fidelity

PHYSICAL = [n for n, p in PRESETS.items() if p.physical]


def test_the_physical_presets_exist_and_the_ideal_ones_stay_ideal() -> None:
    assert {"quanser-aero", "quanser-aero2"} <= set(PHYSICAL)
    assert not PRESETS["paper"].physical and not PRESETS["quanser-heli"].physical


@pytest.mark.parametrize("name", PHYSICAL)
def test_qacc_equals_the_lagrangian_of_beam_and_rotors(name: str, rng) -> None:
    assert physical_qacc_fidelity(PRESETS[name], rng, 300) < 1e-6


def test_qacc_equals_the_lagrangian_with_every_term_switched_on(rng) -> None:
    p = PRESETS["quanser-aero"].replace(L=0.02, h=0.012, coulomb_pitch=0.003,
                                        coulomb_yaw=0.004, beam_ixx=0.004, Jp=0.001,
                                        Jy=0.002)
    assert physical_qacc_fidelity(p, rng, 300) < 1e-6


#: The terms real AERO logs ask for (issue 19): the beam's air drag, per-direction thrust,
#: a centre of mass behind the pitch axis, a one-sided spring above 0.2 rad (unit D).
AIR_TERMS = dict(beam_drag_pitch=0.004, beam_drag_yaw=0.006, thrust_reverse_pitch=1.6,
                 thrust_reverse_yaw=0.7, beam_tilt=0.15, beam_ixx=0.002, pitch_spring=0.04,
                 pitch_spring_from=0.2)


def test_qacc_equals_the_lagrangian_with_air_drag_reverse_thrust_and_negative_L(rng) -> None:
    p = PRESETS["quanser-aero"].replace(L=-0.02, h=0.012, coulomb_pitch=0.003, **AIR_TERMS)
    assert physical_qacc_fidelity(p, rng, 300) < 1e-6


@pytest.mark.parametrize("field, factor", [("beam_drag_pitch", 2.0), ("beam_drag_yaw", 2.0),
                                           ("thrust_reverse_pitch", 1.5),
                                           ("thrust_reverse_yaw", 1.5),
                                           ("beam_tilt", 1.5), ("pitch_spring", 2.0),
                                           ("pitch_spring_from", -1.0)])
def test_the_lagrangian_check_sees_each_new_air_term(field: str, factor: float, rng) -> None:
    from twin.plant import validation

    p = PRESETS["quanser-aero"].replace(**AIR_TERMS)
    wrong = p.replace(**{field: factor * getattr(p, field)})
    real = validation.physical_accel
    try:
        validation.physical_accel = lambda q, *a: real(wrong, *a)
        assert physical_qacc_fidelity(p, rng, 50) > 1e-4
    finally:
        validation.physical_accel = real


def test_the_air_terms_are_checked_and_a_negative_L_is_physical_only() -> None:
    aero = PRESETS["quanser-aero"]
    for field, bad in (("beam_drag_pitch", -1e-3), ("beam_drag_yaw", float("nan")),
                       ("thrust_reverse_pitch", 0.0), ("thrust_reverse_yaw", -1.0),
                       ("beam_tilt", 1.6)):
        with pytest.raises(ParameterError, match=field):
            aero.replace(**{field: bad})
    with pytest.raises(ParameterError, match="pitch_spring"):
        aero.replace(pitch_spring=-0.01)
    with pytest.raises(ParameterError, match="'pitch_spring' must be 0 in the ideal"):
        PRESETS["paper"].replace(pitch_spring=0.01)
    behind = aero.replace(L=-5.5e-4)              # centre of mass behind the axis: valid
    assert behind.model().L == 1e-7               # the nominal model's floor (eqs. 4-5: L > 0)
    with pytest.raises(ParameterError, match="'L' must be > 0"):
        PRESETS["paper"].replace(L=-1e-3)
    with pytest.raises(ParameterError, match="'L'"):
        aero.replace(L=-2.0)


def test_batched_rigs_with_the_air_terms_equal_single_twins_bit_for_bit(rng) -> None:
    base = PRESETS["quanser-aero"].replace(L=-5e-4, **AIR_TERMS)
    rigs = [base.perturbed(rng, 0.2) for _ in range(3)]
    batch = BatchTwin(rigs, nthread=2)
    single = [Twin(p) for p in rigs]
    x0 = np.array([[0.2, 0.0, -1.5, 2.0], [0.1, 0.3, 1.0, -3.0], [-0.3, 0.0, 0.5, 1.0]])
    batch.reset(x0)
    for i, tw in enumerate(single):
        tw.reset(*x0[i])
    u = rng.uniform(-20.0, 20.0, (300, 3, 2))     # both directions: reverse thrust acts
    step_batch_and_twins(batch, single, u)
    sel = np.array([1, 2], dtype=np.int32)
    for k in range(50):
        batch.step(u[k], ids=sel)
        for i in sel:
            single[i].step(u[k, i])
    for i in sel:
        assert np.array_equal(batch.state[i], single[i].state)


def test_the_pitch_spring_acts_above_its_angle_only() -> None:
    """MuJoCo's deadband tendon: torque -k (theta - from) above from, none below."""
    import mujoco

    from twin.plant.model_builder import build_model

    p = PRESETS["quanser-aero"].replace(pitch_spring=0.04, pitch_spring_from=0.3)
    m = build_model(p, backlash=False, lock="yaw")
    d = mujoco.MjData(m)
    dof = m.jnt_dofadr[m.joint("pitch").id]
    for theta, torque in ((-0.5, 0.0), (0.3, 0.0), (0.5, -0.008), (0.9, -0.024)):
        d.qpos[m.jnt_qposadr[m.joint("pitch").id]] = theta
        mujoco.mj_forward(m, d)
        assert d.qfrc_spring[dof] == pytest.approx(torque, abs=1e-15)
    # k = 0: the same tendon (one model structure for calibrate's batch), and no torque
    m0 = build_model(PRESETS["quanser-aero"], backlash=False, lock="yaw")
    d0 = mujoco.MjData(m0)
    assert m0.tendon_stiffness[m0.tendon("pitch_spring").id] == 0.0
    d0.qpos[m0.jnt_qposadr[m0.joint("pitch").id]] = 0.9
    mujoco.mj_forward(m0, d0)
    assert d0.qfrc_spring[m0.jnt_dofadr[m0.joint("pitch").id]] == 0.0


def test_beam_air_drag_slows_a_free_swing_quadratically() -> None:
    """-c theta'|theta'|: the drag's loss over a swing grows with its amplitude."""
    p = PRESETS["quanser-aero"]
    lost = []
    for c in (0.0, 0.01):
        tw = Twin(p.replace(beam_drag_pitch=c), backlash=False, lock="yaw")
        tw.reset(0.0, 0.0, 2.0, 0.0)
        peak = 0.0
        for _ in range(int(1.0 / tw.control_period)):
            tw.step([0.0, 0.0])
            peak = max(peak, tw.state[0])
        lost.append(peak)
    assert lost[1] < lost[0]


def test_the_lagrangian_check_fails_on_a_wrong_rotor_inertia(rng) -> None:
    """The check can fail: a model built with other rotor inertias is caught."""
    from twin.plant import validation

    p = PRESETS["quanser-aero"]
    wrong = p.replace(rotor_inertia_pitch=2 * p.rotor_inertia_pitch)
    real = validation.physical_accel
    try:
        validation.physical_accel = lambda q, *a: real(wrong, *a)
        assert physical_qacc_fidelity(p, rng, 50) > 1e-3
    finally:
        validation.physical_accel = real


@pytest.mark.parametrize("name", PHYSICAL)
def test_rotors_settle_at_the_steady_speed_and_signs_match_a_real_aero(name: str) -> None:
    p = PRESETS[name]
    tw = Twin(p, backlash=False, lock="pitch")
    tw.reset()
    n = int(2.0 / tw.control_period)            # 2 s >> the 0.17 s rotor time constant
    for _ in range(n):
        tw.step([10.0, 0.0])
    w = tw.rotor_speed
    assert w[0] == pytest.approx(
        steady_speed(10.0, p.motor_gain_pitch, p.motor_emf_pitch, p.drag_pitch), rel=2e-3)
    assert abs(w[1]) < 0.05 * abs(w[0])
    assert tw.state[3] < 0.0                    # main rotor: yaw negative
    tw = Twin(p, backlash=False, lock="yaw")
    tw.reset()
    for _ in range(n // 4):
        tw.step([0.0, 10.0])
    assert tw.state[0] > 0.0                    # tail rotor's reaction: pitch up
    tw = Twin(p, backlash=False, lock="pitch")
    tw.reset()
    for _ in range(n):
        tw.step([0.0, 10.0])
    assert tw.state[3] > 0.0                    # tail thrust: yaw positive


def test_the_main_rotor_raises_pitch_to_the_thrust_balance() -> None:
    """Pitch settles where the pendulum's torque m g h sin(theta) holds the main thrust."""
    p = PRESETS["quanser-aero"].replace(Dp=0.05)       # damped, to settle within the test
    tw = Twin(p, backlash=False, lock="yaw")
    tw.reset()
    for _ in range(int(20.0 / tw.control_period)):
        tw.step([12.0, 0.0])
    w = steady_speed(12.0, p.motor_gain_pitch, p.motor_emf_pitch, p.drag_pitch)
    torque = p.rotor_arm_pitch * p.thrust_pitch * w * w
    theta = tw.state[0]
    assert p.m * p.g * (p.h * np.sin(theta) + p.L * np.cos(theta)) == pytest.approx(
        torque, rel=1e-2)


def test_batched_physical_rigs_equal_single_twins_bit_for_bit(rng) -> None:
    rigs = [PRESETS["quanser-aero"].perturbed(rng, 0.2) for _ in range(3)]
    batch = BatchTwin(rigs, nthread=2)
    single = [Twin(p) for p in rigs]
    u = rng.uniform(-20.0, 20.0, (300, 3, 2))
    step_batch_and_twins(batch, single, u)
    sel = np.array([0, 2], dtype=np.int32)       # the stepping of some rigs only
    for k in range(50):
        batch.step(u[k], ids=sel)
        for i in sel:
            single[i].step(u[k, i])
    for i in sel:
        assert np.array_equal(batch.state[i], single[i].state)


def test_a_batch_of_mixed_structures_is_refused() -> None:
    with pytest.raises(ValueError, match="one plant structure"):
        BatchTwin([PRESETS["quanser-heli"], PRESETS["quanser-aero"]])


def test_snapshot_restores_rotor_state_bit_for_bit(rng) -> None:
    tw = Twin("quanser-aero")
    u = rng.uniform(-20, 20, (400, 2))
    for k in range(200):
        tw.step(u[k])
    snap = tw.get_state()
    for k in range(200, 400):
        tw.step(u[k])
    end = (tw.state.copy(), tw.rotor_speed.copy())
    tw.set_state(snap)
    for k in range(200, 400):
        tw.step(u[k])
    assert np.array_equal(tw.state, end[0]) and np.array_equal(tw.rotor_speed, end[1])


def test_rotor_speed_reset_and_measurement() -> None:
    tw = Twin("quanser-aero")
    tw.reset(rotor_speed=(100.0, -50.0))
    assert np.array_equal(tw.rotor_speed, [100.0, -50.0])
    assert np.array_equal(tw.measured_rotor_speed, tw.rotor_speed)   # tachometers
    ideal = Twin("quanser-heli")
    assert ideal.rotor_speed is None and ideal.measured_rotor_speed is None
    with pytest.raises(ValueError, match="physical"):
        ideal.reset(rotor_speed=(1.0, 1.0))
    with pytest.raises(ValueError, match="non-finite"):
        tw.reset(rotor_speed=(float("nan"), 0.0))


@pytest.mark.parametrize("field", ["thrust_pitch", "motor_emf_yaw", "rotor_inertia_pitch"])
def test_a_physical_rig_without_a_rotor_constant_is_refused(field: str) -> None:
    with pytest.raises(ParameterError, match=field):
        PRESETS["quanser-aero"].replace(**{field: 0.0})


def test_bad_structure_and_sensor_names_are_refused() -> None:
    with pytest.raises(ParameterError, match="structure"):
        PRESETS["quanser-aero"].replace(structure="rotors")
    with pytest.raises(ParameterError, match="rotor_speed_sensor"):
        PRESETS["quanser-heli"].replace(rotor_speed_sensor="tachometer")
    with pytest.raises(ParameterError, match="triangle"):
        PRESETS["quanser-aero"].replace(beam_ixx=1.0)


def test_a_physical_parameter_file_round_trips(tmp_path) -> None:
    p = PRESETS["quanser-aero2"].replace(L=-3e-4, **AIR_TERMS)
    p.save(tmp_path / "aero2.toml")
    text = (tmp_path / "aero2.toml").read_text()
    assert "[rotors]" in text and "[beam]" in text and 'structure = "physical"' in text
    assert HeliParams.load(tmp_path / "aero2.toml") == p


def test_nominal_gains_follow_the_rotor_constants() -> None:
    p = PRESETS["quanser-aero"]
    assert p.with_nominal_gains() == p            # the preset's K are its rotors' already
    moved = p.replace(thrust_pitch=2 * p.thrust_pitch).with_nominal_gains()
    assert moved.Kpp == pytest.approx(2 * p.Kpp, rel=1e-12) and moved.Kyy == p.Kyy
    assert PRESETS["paper"].with_nominal_gains() is PRESETS["paper"]


@pytest.mark.parametrize("tilted", [False, True])
def test_the_nominal_model_of_a_physical_rig_has_its_inertia_at_level(tilted: bool) -> None:
    """The controllers' HeliModel of a physical rig: its pitch and yaw inertia at level
    equal MuJoCo's mass matrix there (rotor spins excluded), also with the beam's principal
    axes tilted (its yaw inertia at level is then ixx sin^2 + izz cos^2 of the tilt)."""
    import mujoco

    p = PRESETS["quanser-aero"]
    if tilted:
        p = p.replace(beam_ixx=0.003, beam_tilt=0.3)
        assert p.model().Jy < PRESETS["quanser-aero"].model().Jy
    tw = Twin(p, backlash=False)
    tw.reset()
    full = np.zeros((tw.model.nv, tw.model.nv))
    mujoco.mj_fullM(tw.model, tw.data, full)
    pitch, yaw = tw.idx.dof
    nominal = p.model()
    assert nominal.a1 == pytest.approx(full[pitch, pitch], rel=1e-6)
    assert nominal.b1(0.0) == pytest.approx(full[yaw, yaw], rel=1e-6)


def test_a_recording_holds_the_rotor_speeds_and_spins_the_rotors(tmp_path) -> None:
    """simulate on a physical rig with tachometers: /rotor/<ax> in the recording and its
    export, and the 3D rotors turn on their hinges."""
    from rerun.chunk import RrdReader  # noqa: F401 (rerun's own reader must read the file)

    from twin.cli.main import main as heli2dof
    from twin.recording.replay import load_recording

    rrd = tmp_path / "aero.rrd"
    assert heli2dof(["simulate", "--params", "quanser-aero", "--controller", "smc",
                     "--duration", "2", "--rrd", str(rrd)]) == 0
    rec = load_recording(rrd)
    speed = rec.pair("/rotor/{ax}:measured")
    assert speed.shape == (rec.n, 2) and np.all(np.isfinite(speed))
    assert np.max(np.abs(speed)) > 10.0                   # the rotors did spin up
    assert heli2dof(["replay", str(rrd), "--export", str(tmp_path / "a.csv")]) == 0
    header = (tmp_path / "a.csv").read_text().splitlines()[0]
    assert "/rotor/pitch:measured" in header and "/rotor/yaw:measured" in header
    moving = {str(c.entity_path) for c in RrdReader(str(rrd)).stream().collect().stream()
              if not c.is_static}
    assert any(p.endswith("/main_rotor") for p in moving)     # its hinge transform per step
    assert any(p.endswith("/tail_rotor") for p in moving)


@pytest.mark.network
def test_a_served_physical_twin_in_lockstep_equals_sim() -> None:
    """The physical rig through the MAVLink rig server and host, in lockstep, gives the
    in-process run's trajectory bit for bit (the exact supplement)."""
    from _mavlink_support import max_diff, paper_run

    from twin.hal.loopback import serve_in_thread

    direct = paper_run("sim:", 1.0, controller="smc", params="quanser-aero")
    with serve_in_thread("quanser-aero", lockstep=True) as server:
        served = paper_run(f"udpout:127.0.0.1:{server.address[1]}", 1.0, controller="smc",
                           params="quanser-aero")
    assert not served.stopped_early, served.stop_reason
    assert max_diff(direct, served)["true_state"] == 0.0
    # the profile's optional rotor speeds (ACTUATOR_OUTPUT_STATUS.actuator[4..5], float32)
    n = served.log.n
    assert served.log.rotor_speed_measured
    np.testing.assert_allclose(served.log.rotor_speed[:n], direct.log.rotor_speed[:n],
                               rtol=1e-6, atol=1e-4)


def test_the_physical_rig_runs_in_a_sweep_and_the_gymnasium_env() -> None:
    from twin.envs.heli_env import Heli2DOFEnv

    env = Heli2DOFEnv(params="quanser-aero")
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    batch = BatchTwin("quanser-aero", 4, nthread=1)
    batch.step(np.full((4, 2), 5.0))
    assert np.all(batch.rotor_speed[:, 0] > 0.0)


@pytest.mark.parametrize("name", ["quanser-aero-unitF.toml", "quanser-aero-unitF-table.toml",
                                  "quanser-aero2-unitD.toml", "quanser-aero2-unitD-weight.toml"])
def test_the_calibrated_unit_files_load_and_step(name: str) -> None:
    from pathlib import Path

    from twin.plant.params import load_params

    p = load_params(Path(__file__).resolve().parents[1] / "docs" / "calibration" / name)
    assert p.physical and p.with_nominal_gains() == p
    tw = Twin(p)
    tw.reset(p.rest_pitch)
    for _ in range(100):
        tw.step([10.0, 5.0])
    assert np.isfinite(tw.state).all() and tw.rotor_speed[0] > 0

