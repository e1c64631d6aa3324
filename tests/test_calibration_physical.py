"""calibrate on the ``physical`` structure: the log simulator equals the twin, the structural
choice of what a log can fit (the rotor-speed scale without tachometers), rotor-speed
columns, and (``slow``, skipped without ``../shared/data``) the real AERO logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from twin.calibration.fit import candidate_parameters
from twin.calibration.logs import ExperimentLog, LogError, read_log
from twin.calibration.simulate import LogSimulator
from twin.cli.main import main as heli2dof
from twin.plant.glue import AVAILABLE as GLUE_COMPILED
from twin.plant.params import PRESETS
from twin.plant.twin import Twin

ROOT = Path(__file__).resolve().parents[1]
#: ../shared/data/aero beside the project (or beside the worktrees' folder)
DATA = next((p for p in (ROOT.parent / "shared" / "data" / "aero",
                         ROOT.parent.parent / "shared" / "data" / "aero") if p.is_dir()),
            ROOT.parent / "shared" / "data" / "aero")
AERO = PRESETS["quanser-aero"]


def _twin_log(params, lock, u, speeds=False, backlash=True) -> ExperimentLog:
    tw = Twin(params, lock=lock, backlash=backlash)
    tw.reset(0.0, 0.0)
    y = np.empty((len(u), 2))
    w = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        y[k] = tw.state[:2]
        w[k] = tw.rotor_speed
        tw.step(uk)
    if lock is not None:
        y[:, 1 if lock == "yaw" else 0] = np.nan
    return ExperimentLog(Path(f"{lock}.log"), np.arange(len(u)) * params.control_period, u,
                         y, lock, w=w if speeds else None)


#: the physical glue's two paths: numpy, and numba's compiled loop where it is installed
GLUES = [False, pytest.param(True, marks=pytest.mark.skipif(
    not GLUE_COMPILED, reason="numba is not installed (the fast extra)"))]


@pytest.mark.parametrize("compiled", GLUES)
@pytest.mark.parametrize("lock", [None, "yaw", "pitch"])
def test_the_log_simulator_is_the_twin_bit_for_bit(lock, compiled) -> None:
    """On either path of the glue before each physics step (numpy, or numba's loop)."""
    u = np.zeros((400, 2))
    u[20:200, 0] = 12.0
    u[150:350, 1] = -8.0
    lg = _twin_log(AERO, lock, u, speeds=True)
    sim = LogSimulator(lg)
    sim.compiled_glue = compiled
    out = sim.run([AERO, AERO.replace(Dp=2 * AERO.Dp)])
    ax = [i for i in range(2) if np.isfinite(lg.y[:, i]).all()]
    assert np.array_equal(out[0][:, ax], lg.y[:, ax])
    assert np.array_equal(sim.speeds[0], lg.w)
    assert not np.array_equal(out[1], out[0])


def test_without_tachometers_the_rotor_speed_scale_is_held() -> None:
    u = np.zeros((300, 2))
    u[10:, 0] = 10.0
    lg = _twin_log(AERO, "yaw", u)
    names, why = candidate_parameters([lg], AERO, backlash=True)
    assert "motor_emf_pitch" not in names and "rotor-speed scale" in why["motor_emf_pitch"]
    assert {"thrust_pitch", "rotor_inertia_pitch", "motor_gain_pitch"} <= set(names)
    assert not {"Kpp", "Kyy", "thrust_yaw"} & set(names)    # nominal gains; tail rotor still
    assert "beam_iyy" in why and "m" in why
    lg2 = _twin_log(AERO, "yaw", u, speeds=True)
    names2, _ = candidate_parameters([lg2], AERO, backlash=True)
    assert "motor_emf_pitch" in names2


def test_rotor_speed_columns(tmp_path) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text("t,v,th,w\n" + "\n".join(f"{k * 0.002},{5.0},{0.001 * k},{3.0 * k}"
                                            for k in range(1500)))
    cols = {"time": "t", "Vp": "v", "theta": "th", "wp": "w:rpm"}
    lg = read_log(csv, AERO, columns=cols, lock="yaw")
    assert lg.measured_speeds == (0,)
    assert lg.w[10, 0] == pytest.approx(30.0 * 2 * np.pi / 60)
    with pytest.raises(LogError, match="physical structure"):
        read_log(csv, PRESETS["quanser-heli"], columns=cols, lock="yaw")


@pytest.mark.slow
@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_unit_f_pitch_pulse_fits_physical_better_than_ideal(tmp_path) -> None:
    """The real AERO's pitch pulse (PROVENANCE.md): the physical twin fitted by calibrate
    re-simulates it to >= 90 %."""
    s = tmp_path / "s.json"
    assert heli2dof(["calibrate", str(DATA / "finn_aero_ol_pitch_pulse.csv.gz"), "--params",
                     "quanser-aero", "--lock", "yaw", "--columns",
                     "time=time,Vp=pitch_voltage,theta=pitch_angle", "--starts", "1",
                     "--out", str(tmp_path / "f.toml"), "--summary", str(s), "--quiet"]) == 0
    fit = json.loads(s.read_text())["fit_percent"]["pitch"]
    assert fit >= 90.0, fit


UNIT_F = Path(__file__).resolve().parents[1] / "docs" / "calibration" / "quanser-aero-unitF.toml"


def test_the_published_unit_f_file_loads_in_the_twin() -> None:
    from twin.plant.params import load_params

    p = load_params(UNIT_F)
    assert p.physical and p.name == "quanser-aero-unitF"
    tw = Twin(p)
    tw.reset(0.0, 0.0)
    for _ in range(50):
        tw.step([10.0, 5.0])
    assert np.isfinite(tw.state).all() and tw.rotor_speed[0] > 0


@pytest.mark.slow
@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_published_unit_f_file_scores_as_documented(tmp_path) -> None:
    """docs/calibration.md section 9: the file re-simulates the pitch pulse to 90.8 % and
    the spin-down to 96.6 % (no fit; the earlier -equaldrag file 90.8 / 96.5 %)."""
    s = tmp_path / "score.json"
    assert heli2dof(["calibrate", str(DATA / "finn_aero_ol_pitch_pulse.csv.gz"),
                     str(DATA / "finn_aero_ol_zerov_pitchlocked.csv.gz"), "--params",
                     str(UNIT_F), "--lock", "yaw,pitch", "--start", "0,5.6",
                     "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle",
                     "--columns", "time=time,psi=yaw_angle", "--score-only",
                     "--summary", str(s)]) == 0
    rows = json.loads(s.read_text())["logs"]
    assert rows[0]["pitch"] == pytest.approx(90.8, abs=0.1)
    assert rows[1]["yaw"] == pytest.approx(96.6, abs=0.1)


def test_the_physical_batch_gives_the_same_floats_on_one_thread_or_two() -> None:
    """A physical log's batch runs on one thread by default, whatever the machine's load
    (a second one spins at every step: process CPU); given two, the angles must not
    change."""
    import twin.calibration.simulate as simulate

    u = np.zeros((300, 2))
    u[10:200, 0] = 12.0
    u[100:, 1] = 9.0
    lg = _twin_log(AERO, None, u)
    sets = [AERO.replace(Dp=AERO.Dp * (1 + 0.1 * i)) for i in range(simulate.PHYSICAL_THREAD_SETS)]
    runs = {n: LogSimulator(lg, nthread=2, physical_threads=n).run(sets) for n in (1, 2)}
    assert np.array_equal(runs[1], runs[2])
    assert LogSimulator(lg).physical_threads == 1
    assert simulate._physical_threads(len(sets), 1) == 1
    assert simulate._physical_threads(len(sets), 2) == 2
    assert simulate._physical_threads(3, 2) == 1


@pytest.mark.parametrize("compiled", GLUES)
def test_without_backlash_the_log_simulator_is_the_twin_bit_for_bit(compiled) -> None:
    """No gear chain: the glue has no follower to clamp, the command goes to the motors."""
    u = np.zeros((300, 2))
    u[20:200, 0] = 30.0                     # beyond the limit: clamped
    u[150:, 1] = -8.0
    lg = _twin_log(AERO, None, u, speeds=True, backlash=False)
    sim = LogSimulator(lg, backlash=False)
    sim.compiled_glue = compiled
    out = sim.run([AERO, AERO.replace(Dy=2 * AERO.Dy)])
    assert np.array_equal(out[0], lg.y) and np.array_equal(sim.speeds[0], lg.w)
    assert not np.array_equal(out[1], out[0])


@pytest.mark.parametrize("compiled", GLUES)
def test_the_log_simulator_is_the_twin_with_beam_drag_and_reverse_thrust(compiled) -> None:
    """The structure terms of the beam's air drag and per-direction thrust run in the log
    simulator exactly as in ``Twin.step`` (``twin.plant.glue``)."""
    p = AERO.replace(beam_drag_pitch=0.01, beam_drag_yaw=0.02, thrust_reverse_pitch=1.6,
                     thrust_reverse_yaw=0.7)
    u = np.zeros((400, 2))
    u[20:200, 0] = -14.0
    u[150:350, 1] = -9.0
    u[250:, 0] = 12.0
    lg = _twin_log(p, None, u, speeds=True)
    sim = LogSimulator(lg)
    sim.compiled_glue = compiled
    out = sim.run([p, AERO])
    assert np.array_equal(out[0], lg.y)
    assert np.array_equal(sim.speeds[0], lg.w)
    assert not np.array_equal(out[1], out[0])


def test_a_physical_base_with_its_mass_on_the_axis_has_a_search_box_for_L() -> None:
    """The published unit F file has L = 0 (its encoder zero is the hanging rest): L's box
    spans both signs instead of collapsing to [0, 0]; the new beam terms have boxes too."""
    from twin.calibration.fit import bounds_for
    from twin.plant.params import load_params

    p = load_params(UNIT_F)
    assert p.L == 0.0
    lo, hi = bounds_for("L", p)
    assert lo < 0.0 < hi
    assert bounds_for("beam_tilt", p) == (-0.5, 0.5)
    assert bounds_for("beam_drag_yaw", p)[1] > 0.0


def _one_of_each_written(base):
    """``base`` with each of ``simulate.WRITTEN`` moved (the beam's inertias keep the
    triangle inequality), and one set with all of them moved, the beam tilted and its centre
    of mass behind the axis."""
    from twin.calibration.simulate import WRITTEN

    rng = np.random.default_rng(7)
    out = []
    for name in WRITTEN:
        v = getattr(base, name)
        change = {name: v * 1.037 if v else 0.0123}
        if name in ("beam_iyy", "beam_izz"):        # the flat beam: izz = ixx + iyy
            change = {"beam_iyy": base.beam_iyy * 1.037, "beam_izz": base.beam_izz * 1.037}
        out.append(base.replace(**change))
    moved = {n: getattr(base, n) * rng.uniform(0.9, 1.1) for n in WRITTEN}
    f = rng.uniform(0.9, 1.1)
    moved.update({n: getattr(base, n) * f for n in ("beam_ixx", "beam_iyy", "beam_izz")},
                 beam_tilt=0.2, L=-0.003)
    out.append(base.replace(**moved))
    return out


@pytest.mark.parametrize(("lock", "backlash"), [(None, True), ("yaw", False)])
def test_written_model_fields_are_the_compiled_model_bit_for_bit(lock, backlash) -> None:
    """The physical log simulator compiles one model and writes each parameter set's values
    into the batch's per-set fields (``write_physical_fields``, then ``mj_setConst``): every
    array field and option of each set's model equals ``build_model``'s for that set."""
    from mujoco import batch as mjbatch

    from twin.calibration.simulate import _PhysicalAddresses, write_physical_fields
    from twin.plant.model_builder import build_model

    base = AERO.replace(control_rate_hz=500.0)
    sets = [base, *_one_of_each_written(base)]
    template = build_model(base, backlash=backlash, lock=lock)
    b = mjbatch.Batch(template, len(sets), 1)
    write_physical_fields(b, sets, _PhysicalAddresses.of(template))
    b.set_const()
    for i, p in enumerate(sets):
        want, got = build_model(p, backlash=backlash, lock=lock), b.get_model(i)
        for name in dir(want):
            a = getattr(want, name)
            if not name.startswith("_") and isinstance(a, np.ndarray):
                assert np.array_equal(a, getattr(got, name), equal_nan=True), (i, name)
        for name in dir(want.opt):
            a = getattr(want.opt, name)
            if not name.startswith("_") and not callable(a):
                assert np.array_equal(np.asarray(a), np.asarray(getattr(got.opt, name))), name


def test_each_parameter_set_of_a_run_is_its_own_twin_bit_for_bit() -> None:
    """Sets of one run that share set 0's compiled model, one with a tilted beam whose
    centre of mass is off the axis (another template: the compiler's ``body_sameframe``),
    one with another gear slope (its own), one tilted by less than the compiler's frame
    tolerance might see (its own): each re-simulates its own twin's log exactly, on a first
    run and on a second one that re-uses the kept templates."""
    u = np.zeros((300, 2))
    u[20:150, 0] = 12.0
    u[100:250, 1] = -8.0
    assert AERO.beam_tilt == 0.0 and AERO.h > 1e-3    # centre of mass clear of the axis
    sets = [AERO, AERO.replace(m=1.3 * AERO.m, Jp=3 * AERO.Jp, drag_yaw=2 * AERO.drag_yaw),
            AERO.replace(beam_tilt=0.1, L=-0.002, rotor_inertia_yaw=1.5 * AERO.rotor_inertia_yaw),
            AERO.replace(kappa=1.1 * AERO.kappa, thrust_yaw=1.2 * AERO.thrust_yaw),
            AERO.replace(beam_tilt=1e-9)]
    logs = [_twin_log(p, None, u, speeds=True) for p in sets]
    sim = LogSimulator(logs[0])
    for _ in range(2):
        out = sim.run(sets)
        for i, lg in enumerate(logs):
            assert np.array_equal(out[i], lg.y), i
            assert np.array_equal(sim.speeds[i], lg.w), i
    assert len(sim._templates) == 4
