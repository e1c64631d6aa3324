"""heli2dof validate: a closed-loop log against the twin under the same law.

- the twin's own recording, validated on the same parameters with the same law, fits
  100 % (the same HAL path from the same first sample), from the .rrd and from its CSV
  export through --columns;
- a log rate that is not a whole number of physics steps is an error;
- a law the twin drives into a breach is reported as a stop, compared up to it;
- the step and hold-phase figures against hand computations;
- the real AERO log with the example plugin (skipped without ../shared/data).
"""

from __future__ import annotations

import csv
import gzip
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.cli.main import main
from twin.recording.replay import export_recording, load_recording
from twin.validation.validate import fit_percent, hold_phases, reference_steps, step_response

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "docs" / "examples"
# ../shared beside the clone (CI, the main checkout), or two levels up (a worktree)
AERO_LOG = next((p for p in (ROOT.parent / "shared", ROOT.parent.parent / "shared")
                 if p.is_dir()), ROOT.parent / "shared") / "data" / "aero" / \
    "finn_aero_cl_nominal_pd.csv.gz"
COLUMNS = ("time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle,"
           "pitch_ref=pitch_ref,yaw_ref=yaw_ref")


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    """A 3 s PID run of the quanser-heli twin on the paper's sinusoid, recorded."""
    tmp = tmp_path_factory.mktemp("pid")
    rrd = tmp / "pid.rrd"
    assert main(["simulate", "--controller", "pid", "--params", "quanser-heli",
                 "--reference", "paper", "--duration", "3", "--rrd", str(rrd),
                 "--quiet"]) in (0, 1)
    return rrd


def test_the_twins_own_run_fits_100_percent_from_rrd_and_csv(pid_run, tmp_path, capsys):
    out = tmp_path / "v.json"
    assert main(["validate", str(pid_run), "--params", "quanser-heli", "--controller", "pid",
                 "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    rec = load_recording(pid_run)
    assert s["samples"] == rec.n and s["twin"]["stopped_early"] is False
    for ax in ("pitch", "yaw"):
        assert s["axes"][ax]["angle_fit_pct"] > 99.99
        assert s["axes"][ax]["voltage_fit_pct"] > 99.99
    assert s["steps"] == [] and len(s["holds"]) == 0   # a sinusoid: no step, no hold
    # the same log as CSV (replay --export), with the references mapped
    table = tmp_path / "pid.csv"
    export_recording(rec, table)
    # (calibrate's --columns reads NAME:UNIT, so the export's ENTITY:SERIES names go)
    lines = table.read_text().splitlines(keepends=True)
    table.write_text(lines[0].replace(":", ".") + "".join(lines[1:]))
    cols = ("time=time_s,Vp=/input/pitch.u_sent,Vy=/input/yaw.u_sent,"
            "theta=/tracking/pitch.measured,psi=/tracking/yaw.measured,"
            "pitch_ref=/tracking/pitch.y_d,yaw_ref=/tracking/yaw.y_d,"
            "pitch_ref_rate=/rate/pitch.y_d,yaw_ref_rate=/rate/yaw.y_d")
    assert main(["validate", str(table), "--params", "quanser-heli", "--controller", "pid",
                 "--columns", cols, "--summary", str(out)]) == 0
    s2 = json.loads(out.read_text())
    assert s2["axes"]["pitch"]["angle_fit_pct"] > 99.9
    assert s2["axes"]["yaw"]["angle_fit_pct"] > 99.9


def test_the_twins_own_recording_says_what_it_compared(pid_run, tmp_path, capsys):
    """A .rrd of simulate on sim: is the twin's run, not a rig's: validate says so (a
    reproduction check, or two twins), makes no rest-pose claim about the twin's own frame,
    and prints no empty table."""
    out = tmp_path / "v.json"
    assert main(["validate", str(pid_run), "--params", "quanser-heli", "--controller", "pid",
                 "--summary", str(out)]) == 0
    text = capsys.readouterr().out
    assert "LOG is the twin's own run (pid on quanser-heli, rig sim:)" in text
    assert "a reproduction check" in text
    assert "WARNING" not in text and "does not rest" not in text
    assert "where simulate placed the twin" in text
    assert "| step |" not in text and "| hold phase" not in text
    assert "no reference step in the log" in text and "no hold phase in the log" in text
    s = json.loads(out.read_text())
    assert s["log_source"] == {"kind": "twin", "rig": "sim:", "params": "quanser-heli",
                               "controller": "pid", "same_params_and_law": True}
    # another law on the same twin: two twins compared, said as such
    assert main(["validate", str(pid_run), "--params", "quanser-heli", "--controller", "lqr",
                 "--report", str(tmp_path / "rep")]) in (0, 1)
    text = capsys.readouterr().out
    assert "two twins, not a twin against a rig" in text
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "LOG is the twin's own run" in report and "1 physics step per sample" in report


def test_a_mat_log_with_references_by_row(pid_run, tmp_path):
    scipy_io = pytest.importorskip("scipy.io")
    rec = load_recording(pid_run)
    rows = np.vstack([rec.time_s, rec.pair("/input/{ax}:u_sent").T,
                      rec.pair("/tracking/{ax}:measured").T, rec.pair("/tracking/{ax}:y_d").T,
                      rec.pair("/rate/{ax}:y_d").T])
    mat = tmp_path / "pid.mat"
    scipy_io.savemat(mat, {"data": rows})
    out = tmp_path / "v.json"
    assert main(["validate", str(mat), "--params", "quanser-heli", "--controller", "pid",
                 "--columns", "time=0,Vp=1,Vy=2,theta=3,psi=4,pitch_ref=5,yaw_ref=6,"
                 "pitch_ref_rate=7,yaw_ref_rate=8", "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    assert min(s["axes"][ax]["angle_fit_pct"] for ax in ("pitch", "yaw")) > 99.9


def test_a_rate_that_is_not_whole_physics_steps_is_an_error(pid_run, tmp_path, capsys):
    from twin.cli.presets import preset_toml
    from twin.plant.params import PRESETS

    text = preset_toml(PRESETS["quanser-heli"]).replace("control_rate_hz = 1000.0",
                                                        "control_rate_hz = 300.0")
    odd = tmp_path / "odd.toml"
    odd.write_text(text)
    assert main(["validate", str(pid_run), "--params", str(odd), "--controller", "pid"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a whole number of the physics steps" in err[-1]


def test_a_breach_is_reported_as_a_stop_and_compared_up_to_it(pid_run, tmp_path, capsys):
    out = tmp_path / "v.json"
    code = main(["validate", str(pid_run), "--params", "quanser-heli", "--controller",
                 "annibocc", "--gain", "k_a=[0.01,0.01]", "--summary", str(out),
                 "--report", str(tmp_path / "rep")])
    text = capsys.readouterr().out
    assert code == 1
    s = json.loads(out.read_text())
    assert s["twin"]["stopped_early"] and s["twin"]["breached"]
    assert s["samples"] < load_recording(pid_run).n
    assert "the twin STOPPED" in text
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "stopped at" in report
    assert (tmp_path / "rep" / "overlay.rrd").stat().st_size > 0
    pytest.importorskip("matplotlib")
    assert (tmp_path / "rep" / "angles.png").exists()


def test_step_and_hold_figures_by_hand():
    t = np.arange(11) * 0.1
    y = np.array([0, 0, 0.5, 1.2, 1.1, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    r = step_response(t, y, 1, 11, 1.05)
    assert r["overshoot_pct"] == pytest.approx(20.0)
    assert r["settling_s"] == pytest.approx(0.4)   # last outside the 2 % band at index 4
    assert r["steady_state_error_rad"] == pytest.approx(0.05)
    y_d = np.zeros((10, 2))
    y_d[3:, 0] = 1.0
    y_d[6:, 1] = 2.0
    assert reference_steps(y_d) == [(0, 3), (1, 6)]
    assert hold_phases(y_d, min_samples=2) == [(0, 3), (3, 6), (6, 10)]
    ramp = np.column_stack([np.linspace(0, 1, 10), np.zeros(10)])
    assert reference_steps(ramp) == [] and hold_phases(ramp, min_samples=2) == []
    assert fit_percent(np.array([0.0, 1.0]), np.array([0.0, 1.0])) == 100.0
    assert fit_percent(np.ones(3), np.ones(3)) is None


@pytest.mark.skipif(not AERO_LOG.exists(), reason="../shared/data is absent")
def test_the_real_aero_log_with_the_example_plugin(tmp_path, monkeypatch):
    """The example plugin reproduces the logged voltages from the logged angles, and
    validate runs it against the first 8 s of the log (the step at 5 s)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from aero_pd_plugin import AeroPD

    from controllers.base import Reference

    with gzip.open(AERO_LOG, "rt") as fh:
        rows = list(csv.reader(fh))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    col = {k: data[:, i] for i, k in enumerate(head)}
    law = AeroPD(None, 0.002)
    x = np.column_stack([col["pitch_angle"], col["yaw_angle"]])
    ref = np.column_stack([col["pitch_ref"], col["yaw_ref"]])
    u = np.array([law.compute(0.002 * k, np.r_[x[k], 0.0, 0.0],
                              Reference(ref[k], np.zeros(2), np.zeros(2))).u_d
                  for k in range(len(x))])
    logged = np.column_stack([col["pitch_voltage"], col["yaw_voltage"]])
    assert np.max(np.abs(u - logged)) < 1e-6   # the CSV's 10 digits through the sqrt
    short = tmp_path / "finn_8s.csv"
    with short.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows[:4001])
    out = tmp_path / "v.json"
    assert main(["validate", str(short), "--params",
                 str(ROOT / "docs" / "validation" / "aero-ideal.toml"), "--controller",
                 "aero_pd_plugin:AeroPD", "--no-backlash", "--columns", COLUMNS,
                 "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["sample_rate_hz"] == 500.0 and s["physics_substeps"] == 2
    assert s["controller_plugin"] == "aero_pd_plugin:AeroPD"
    assert [(st["axis"], st["t_s"]) for st in s["steps"]] == [("pitch", 5.0), ("yaw", 5.0)]
    assert len(s["holds"]) == 2
    for ax in ("pitch", "yaw"):
        assert s["axes"][ax]["angle_fit_pct"] > 50.0
    sys.modules.pop("aero_pd_plugin", None)


@pytest.mark.skipif(not AERO_LOG.exists(), reason="../shared/data is absent")
def test_the_aeros_pid_and_finite_time_plugins_run_through_validate(tmp_path, monkeypatch,
                                                                    capsys):
    """The author's other two laws (docs/examples/aero_pid_plugin.py) run through validate
    on the twin over the log's references; there is no rig log of them to compare with.
    The PID's integral works off the PD's steady error; a
    PID gain against its rule (kappa < mu) is refused with exit 2."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    with gzip.open(AERO_LOG, "rt") as fh:
        rows = list(csv.reader(fh))
    short = tmp_path / "finn_12s.csv"
    with short.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows[:6001])
    params = str(ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml")
    final = {}
    for law in ("aero_pd_plugin:AeroPD", "aero_pid_plugin:AeroPID",
                "aero_pid_plugin:AeroFiniteTime"):
        out = tmp_path / f"{law.split(':')[1]}.json"
        assert main(["validate", str(short), "--params", params, "--controller", law,
                     "--no-backlash", "--columns", COLUMNS, "--summary", str(out)]) == 0
        s = json.loads(out.read_text())
        assert s["controller_plugin"] == law and s["twin"]["stopped_early"] is False
        final[law] = [st["twin"]["steady_state_error_rad"] for st in s["steps"]]
    pd, pid = (np.abs(final[k]) for k in ("aero_pd_plugin:AeroPD", "aero_pid_plugin:AeroPID"))
    # the integral works off the PD's steady error: on pitch (0.038 -> 0.014 rad with the
    # second unit F file); on yaw that file's PD leaves about 1 degree, which the PID's
    # slower integral does not beat within the 7 s of this short log (0.019 vs 0.018 rad)
    assert pid[0] < pd[0] and pid.sum() < pd.sum()
    assert main(["validate", str(short), "--params", params, "--controller",
                 "aero_pid_plugin:AeroPID", "--gain", "kappa=6,6", "--no-backlash",
                 "--columns", COLUMNS]) == 2
    assert "kappa must be < mu" in capsys.readouterr().err
    for mod in ("aero_pd_plugin", "aero_pid_plugin"):
        sys.modules.pop(mod, None)


def test_the_unit_f_file_with_the_closed_loop_hold_keeps_the_open_loop_thrust():
    """docs/validation/quanser-aero-unitF-cl.toml is the open-loop calibration with the main
    rotor's forward thrust from the closed-loop hold: its reverse thrust (all the open-loop
    logs saw) is the calibrated file's, and nothing else differs but the nominal gains."""
    from twin.plant.params import load_params

    ol = load_params(ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml")
    cl = load_params(ROOT / "docs" / "validation" / "quanser-aero-unitF-cl.toml")
    assert cl.thrust_pitch * cl.thrust_reverse_pitch == pytest.approx(ol.thrust_pitch, rel=1e-12)
    assert cl.thrust_pitch / ol.thrust_pitch == pytest.approx(0.969, rel=1e-12)
    same = {k: v for k, v in cl.replace(thrust_pitch=ol.thrust_pitch, thrust_reverse_pitch=1.0,
                                        Kpp=ol.Kpp, name=ol.name, source=ol.source)
            .__dict__.items()}
    assert same == ol.__dict__


@pytest.mark.skipif(not AERO_LOG.exists(), reason="../shared/data is absent")
@pytest.mark.parametrize("params, pitch_fit, hold_pct", [
    ("docs/calibration/quanser-aero-unitF.toml", 90.0, 10.0),
    # docs/validation.md's first-file tables (91.1 / 94.6 %, +3.7 / +8.3 %; with the hold
    # 96.3 / 95.0 %, -2.7 / +3.7 %)
    ("docs/validation/quanser-aero-unitF-first.toml", 90.0, 10.0),
    ("docs/validation/quanser-aero-unitF-first-cl.toml", 95.0, 5.0),
    # (the -cl file's 5 % hold was the first open-loop file's; on the second, which balances
    # the hold within its friction already, x 0.969 leaves 8.4 %)
    ("docs/validation/quanser-aero-unitF-cl.toml", 95.0, 10.0)])
def test_the_unit_f_twins_on_the_whole_closed_loop_log(params, pitch_fit, hold_pct, tmp_path,
                                                       monkeypatch):
    """docs/validation.md's calibrated rows: the PD log's whole 30 s, the file's fitted play
    on (no --no-backlash)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    table = tmp_path / "finn.csv"
    with gzip.open(AERO_LOG, "rt") as fh:
        table.write_text(fh.read())
    out = tmp_path / "v.json"
    assert main(["validate", str(table), "--params", str(ROOT / params), "--controller",
                 "aero_pd_plugin:AeroPD", "--columns", COLUMNS, "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["axes"]["pitch"]["angle_fit_pct"] > pitch_fit
    assert s["axes"]["yaw"]["angle_fit_pct"] > 90.0
    hold = s["holds"][-1]["difference_pct"]
    assert max(abs(h) for h in hold) < hold_pct
    sys.modules.pop("aero_pd_plugin", None)


@pytest.mark.skipif(not AERO_LOG.exists(), reason="../shared/data is absent")
def test_the_static_check_balances_the_file_with_the_closed_loop_hold(tmp_path, monkeypatch,
                                                                      capsys):
    """docs/examples/aero_static_check.py at the rig's hold: the second open-loop file is within
    its friction of the hold (forward thrust x 0.969 balances it; the first file needed x 1.290),
    the file with the hold balances."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from aero_static_check import main as check

    for params, factor in (("docs/calibration/quanser-aero-unitF.toml", "x 0.969"),
                           ("docs/validation/quanser-aero-unitF-cl.toml", "x 1.000")):
        assert check([str(AERO_LOG), str(ROOT / params)]) == 0
        assert f"balances pitch: {factor}" in capsys.readouterr().out
    sys.modules.pop("aero_static_check", None)
