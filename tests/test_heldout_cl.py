"""The closed-loop PD log of unit F as a fit log of the judged kind (docs/calibration.md
section 9, "The closed-loop log as a 2-DOF fit log"): both axes free, both rotors driven,
the applied voltages read as the inputs of an open-loop log. The logs are third-party data
and not in the project: these tests skip when ``../shared/data/aero`` is absent."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from twin.cli.main import main as heli2dof

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import heldout  # noqa: E402  (tools/heldout.py: the logs' commands, one place)

sys.path.remove(str(ROOT / "tools"))
DATA = heldout.default_data()
HAVE_DATA = (DATA / heldout.CL_FILE).exists()
PUBLISHED = ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"
# the earlier published file: the main rotor's drag assumed equal to the tail's
EQUALDRAG = ROOT / "docs" / "calibration" / "quanser-aero-unitF-equaldrag.toml"
CL = heldout.CL_OPEN_LOOP
needs_data = pytest.mark.skipif(not HAVE_DATA, reason="../shared/data/aero is absent")


def _replay(tmp_path: Path, params: Path) -> dict:
    """``heli2dof calibrate --score-only`` of the closed-loop log, read open loop."""
    out = tmp_path / f"{params.stem}-score.json"
    assert heli2dof(["calibrate", str(DATA / CL.file), "--params", str(params),
                     "--columns", CL.columns, "--score-only", "--quiet",
                     "--summary", str(out)]) == 0
    return json.loads(out.read_text())["logs"][0]


@needs_data
def test_the_closed_loop_replay_drifts_by_the_main_rotors_assumed_drag(tmp_path):
    """Replayed open loop, the earlier published file's (-equaldrag) yaw runs away from the
    rig's hold (the PD held it at 0.75 rad; the twin turns on at 0.45 rad/s: -1322 %): at the hold's
    voltages (9.6 V main, 11.6 V tail) the tail's thrust outweighs the main rotor's drag
    torque by more than the yaw's Coulomb band. That drag is the file's one assumed constant
    (the tail's value, no open-loop log observes it). At the closed-loop fit's value
    (3.68e-7 N m s^2, 1.8 times) the replay's yaw sticks in the band (65.8 %) and its pitch
    keeps its level (70.2 against 71.5 %): the judged kind of log pins the main rotor's
    drag, which decides the yaw of a main-rotor step."""
    published = _replay(tmp_path, EQUALDRAG)
    assert published["yaw"] < 0.0 and 60.0 < published["pitch"] < 80.0
    text = EQUALDRAG.read_text()
    moved = tmp_path / "drag.toml"
    moved.write_text(re.sub(r"(?m)^drag_pitch = .*$", "drag_pitch = 3.68e-07", text, count=1))
    assert moved.read_text() != text
    held = _replay(tmp_path, moved)
    assert held["yaw"] > 55.0
    assert held["pitch"] > 60.0


def test_the_published_file_is_the_equal_drag_file_with_its_main_motor_scaled():
    """docs/calibration/quanser-aero-unitF.toml: the earlier file's (-equaldrag) main-rotor
    motor equation scaled as a whole by 1.3 (Kt/R, kQ and the rotor inertia: the rotor's
    speed is unchanged for any voltage, its reaction on the yaw x 1.3), nothing else but
    the nominal gains that follow."""
    from twin.plant.params import load_params

    pub, cand = load_params(EQUALDRAG), load_params(PUBLISHED)
    names = ("motor_gain_pitch", "drag_pitch", "rotor_inertia_pitch")
    for n in names:
        assert getattr(cand, n) == pytest.approx(1.3 * getattr(pub, n), rel=1e-12)
    back = cand.replace(**{n: getattr(pub, n) for n in names}, name=pub.name,
                        source=pub.source).with_nominal_gains()
    for key, value in pub.__dict__.items():
        got = back.__dict__[key]
        assert got == (pytest.approx(value, rel=1e-12, abs=1e-15)
                       if isinstance(value, float) else value), key
    assert cand.with_nominal_gains() == cand


@needs_data
def test_the_published_file_keeps_the_open_loop_logs_and_holds_the_closed_loop_replay(
        tmp_path, monkeypatch):
    """The published file on every unit F log: the four open-loop logs as the earlier file
    (90.8 / 95.0 / 87.3, 92.1 / 96.6 % against 90.8 / 95.0 / 87.3, 92.2 / 96.5 %), the
    closed-loop log replayed open loop 85.5 / 89.1 % (the earlier file 71.5 / -1322 %) and
    through validate 97.9 / 98.3 % (97.9 / 94.7 %). The scale came from that log, so its
    rows are in-sample (a one-number scan)."""
    out = tmp_path / "score.json"
    scored = [*heldout.LOGS, CL]
    assert heli2dof(["calibrate", *heldout.log_args(scored, DATA), "--params", str(PUBLISHED),
                     "--score-only", "--quiet", "--summary", str(out)]) == 0
    got = {lg.key: entry for lg, entry in
           zip(scored, json.loads(out.read_text())["logs"], strict=True)}
    assert got["pp"]["pitch"] > 90.5 and got["yp"]["yaw"] > 94.5
    assert got["zf"]["pitch"] > 87.0 and got["zf"]["yaw"] > 91.5 and got["zl"]["yaw"] > 96.0
    assert got["cl"]["pitch"] > 85.0 and got["cl"]["yaw"] > 87.0
    monkeypatch.syspath_prepend(str(ROOT / "docs" / "examples"))
    v = tmp_path / "v.json"
    assert heli2dof(["validate", str(DATA / heldout.CL_FILE), "--params", str(PUBLISHED),
                     "--controller", "aero_pd_plugin:AeroPD", "--no-backlash",
                     "--columns", heldout.CL_COLUMNS, "--summary", str(v)]) == 0
    axes = json.loads(v.read_text())["axes"]
    assert axes["pitch"]["angle_fit_pct"] > 97.0 and axes["yaw"]["angle_fit_pct"] > 97.0
    sys.modules.pop("aero_pd_plugin", None)


@pytest.mark.slow
@needs_data
def test_the_closed_loop_log_fitted_on_its_first_half_holds_its_tail(tmp_path):
    """The closed-loop log as a 2-DOF fit log, its first 15 s (the rest and the step to
    the hold) fitted from the earlier published file (-equaldrag, ``--holdout 0.5``):
    99.4 / 99.6 %, and the kept-out 15 s of hold, re-simulated open loop on from there, stay
    within 4.1 / 8.1 mrad RMS (its fit % is no measure: the tail holds still, -628 / -2182 %).
    7-11 min at load 11-15 (130 s CPU)."""
    out, summary = tmp_path / "split-cl.toml", tmp_path / "split-cl.json"
    assert heli2dof(["calibrate", str(DATA / CL.file), "--params", str(EQUALDRAG),
                     "--columns", CL.columns, "--holdout", "0.5", "--quiet",
                     "--out", str(out), "--summary", str(summary)]) == 0
    s = json.loads(summary.read_text())
    assert s["fit_percent"]["pitch"] > 98.0 and s["fit_percent"]["yaw"] > 98.0
    rms = s["holdout"]["rms_error_rad"]
    assert rms["pitch"] < 0.008 and rms["yaw"] < 0.016
    # the main rotor's drag moves off the assumed (tail's) value, as in the whole-log fit
    drag = s["parameters"]["drag_pitch"]
    assert drag["value"] > 1.4 * drag["base"]


def test_a_closed_loop_variant_marks_the_open_loop_logs_as_held_out(tmp_path, monkeypatch):
    """tools/heldout.py's ``alone-cl``: the closed-loop rows (``cl``, ``cl-ol``) are in the
    fit, the four open-loop logs held out; ``loo-*`` never fits the closed-loop log. The
    commands are recorded, not run (the fit and scores are stubbed)."""
    calls = []

    def fake_run(cmd, *, env=None):
        calls.append(cmd)
        if "--out" in cmd:
            Path(cmd[cmd.index("--out") + 1]).write_text("")
            Path(cmd[cmd.index("--summary") + 1]).write_text(json.dumps({}))
        return heldout.Cost(1.0, 0.5, (1.0, 2.0))

    monkeypatch.setattr(heldout, "run", fake_run)
    monkeypatch.setattr(heldout, "score_open_loop", lambda *a: {
        ("pp", "pitch"): 1.0, ("zf", "yaw"): 2.0, ("cl-ol", "yaw"): 3.0})
    monkeypatch.setattr(heldout, "score_closed_loop", lambda *a: {("cl", "pitch"): 4.0})
    col = heldout.variant_column("alone-cl", Path("quanser-aero"), tmp_path, tmp_path,
                                 holdout=0.5, refit=False)
    assert col[("pp", "pitch")] == "*1.0*" and col[("zf", "yaw")] == "*2.0*"
    assert col[("cl-ol", "yaw")] == 3.0 and col[("cl", "pitch")] == 4.0
    assert col[("cpu", "s")] == "0" and col[("load", "1 min")] == "1.0-2.0"
    fitted = calls[0]
    assert str(tmp_path / CL.file) in fitted and CL.columns in fitted
    assert heldout.fit_logs("loo-zf")[0] == [heldout.BY_KEY[k] for k in ("pp", "yp", "zl")]
