"""``heli2dof calibrate``: the rollout simulator equals the twin, hidden parameters are
recovered, logs from the twin, a MAVLink lockstep rig and CSV are read, and bad logs give a
clear error (no traceback).

The logs are short and the control rate of the fitted tests is 250 Hz, to keep the fits
bounded in time; the method is the same at 1 kHz.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.excitation import ExcitationController
from twin.calibration.calibrate import calibrate
from twin.calibration.fit import REFERENCES
from twin.calibration.logs import ExperimentLog, LogError, read_log
from twin.calibration.simulate import LogSimulator
from twin.cli.main import main as heli2dof
from twin.plant.params import PRESETS, HeliParams, load_params
from twin.plant.twin import Twin
from twin.recording.replay import load_recording

SUMMARY_KEYS = {"logs", "lock", "parameters", "fit_percent", "base_fit_percent",
                "rms_error_rad", "holdout", "wall_s", "versions"}
RATE = 250.0


def _base() -> HeliParams:
    return PRESETS["quanser-heli"].replace(control_rate_hz=RATE, name="heli-250hz")


def _hidden(base: HeliParams, rng: np.random.Generator) -> HeliParams:
    """The pitch constants moved by up to +-25 %, plus a pendulum and bearing friction
    (the references m, Jp and the gear are the base's, as a lab would know them)."""
    names = ("Dp",)
    changes = {n: getattr(base, n) * float(rng.uniform(0.75, 1.25)) for n in names}
    assert not set(changes) & REFERENCES
    return base.replace(h=0.01, coulomb_pitch=0.04, name="hidden", **changes)


def _twin_angles(params: HeliParams, lock: str | None, u: np.ndarray,
                 start: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The twin's true angles before each command, stepped one period at a time."""
    tw = Twin(params, lock=lock)
    tw.reset(*start)
    y = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        y[k] = tw.state[:2]
        tw.step(uk)
    return y


def _log(params: HeliParams, lock: str, u: np.ndarray, rng: np.random.Generator,
         noise: float = 2e-4) -> ExperimentLog:
    y = _twin_angles(params, lock, u)
    q = params.encoder_resolution
    y = np.round((y + rng.normal(0.0, noise, y.shape)) / q) * q
    y[:, 1 if lock == "yaw" else 0] = np.nan
    return ExperimentLog(Path(f"{lock}-locked.log"), np.arange(len(u)) / RATE, u, y, lock,
                         quantum=q.copy())


def _profile(kind: str, amplitude: tuple[float, float], offset: tuple[float, float],
             seconds: float, seed: int) -> np.ndarray:
    c = ExcitationController(None, 1.0 / RATE, excitation=kind, amplitude=amplitude,
                             offset=offset, seed=seed, clock_s=0.2, hold_s=0.6)
    ref = None
    return np.array([c.compute(k / RATE, np.zeros(4), ref).u_d
                     for k in range(int(seconds * RATE))])


def test_rollout_simulation_equals_twin_steps(rng) -> None:
    p = PRESETS["quanser-heli"].replace(h=0.01, coulomb_pitch=0.05, coulomb_yaw=0.03,
                                        encoder_counts_pitch=None, encoder_counts_yaw=None)
    u = _profile("prbs", (8.0, 6.0), (6.0, 0.0), 2.0, 1)
    for lock in (None, "yaw", "pitch"):
        y = _twin_angles(p, lock, u, (0.1, 0.2))
        lg = ExperimentLog(Path("x"), np.arange(len(u)) * p.control_period, u, y.copy(), lock)
        sims = LogSimulator(lg).run([p, p.replace(Kpp=0.3, Kyy=0.1)])
        assert np.max(np.abs(sims[0] - y)) < 1e-7, lock
        assert np.max(np.abs(sims[1] - y)) > 1e-3


def test_pitch_excitation_with_yaw_locked_recovers_every_identified_parameter() -> None:
    rng = np.random.default_rng(7)
    base = _base()
    hidden = _hidden(base, rng)
    u = _profile("steps", (9.0, 0.0), (9.0, 0.0), 6.0, 3)
    u += _profile("prbs", (3.0, 0.0), (0.0, 0.0), 6.0, 4)
    lg = _log(hidden, "yaw", np.clip(u, -24, 24), rng)
    cal = calibrate([lg], base, fit=["Dp", "h", "coulomb_pitch"], starts=2)
    s = cal.summary()
    assert set(s) == SUMMARY_KEYS
    assert s["fit_percent"]["pitch"] >= 95.0 > s["base_fit_percent"]["pitch"]
    ident = [n for n, v in s["parameters"].items() if v["identified"]]
    assert len(ident) >= 2, s["parameters"]
    for name in ident:
        assert s["parameters"][name]["value"] == pytest.approx(getattr(hidden, name),
                                                               rel=0.05), name
    for name, v in s["parameters"].items():
        if name not in cal.fit.fitted:
            assert v["value"] == v["base"] and not v["identified"] and v["ci95"] is None
    assert "yaw" not in s["fit_percent"]                      # the locked axis is left out


def test_constant_step_cannot_separate_kappa_from_kpp() -> None:
    """The default analysis on a constant-voltage step: the thrust scale Kpp kappa
    (V - B1) is one number, so kappa is held, Kpp is not reported identified, and the
    yaw constants of a yaw-locked log are not fitted at all."""
    rng = np.random.default_rng(3)
    base = _base()
    hidden = _hidden(base, rng)
    u = np.tile([12.0, 0.0], (int(4 * RATE), 1))
    lg = _log(hidden, "yaw", u, rng)
    cal = calibrate([lg], base, starts=1)
    s = cal.summary()
    assert not s["parameters"]["kappa"]["identified"]
    assert s["parameters"]["kappa"]["value"] == base.kappa
    assert not s["parameters"]["Kpp"]["identified"]
    assert {"Jy", "Dy", "Kyy", "B2", "m"}.isdisjoint(s["parameters"])
    assert "B2" in cal.fit.structural and "m" in cal.fit.structural
    assert s["fit_percent"]["pitch"] >= 95.0


def _aero_csv(path: Path, seconds: float) -> None:
    """An AERO-style pitch step log (at the tests' rate) from the documented tool, as a
    real export looks: a zero-voltage pre-roll, the encoder zeroed where the rig hung,
    sensor noise, a clock that starts late and jitters, and columns the fit does not use."""
    tool = Path(__file__).resolve().parent.parent / "tools" / "aero_step_csv.py"
    subprocess.run([sys.executable, str(tool), str(path), "--duration", str(seconds),
                    "--rate-hz", str(RATE), "--pre-roll", "1", "--encoder-zero", "rest",
                    "--noise-rad", "3e-4", "--t0", "3.217", "--time-jitter", "2e-6",
                    "--extra-columns"], check=True, capture_output=True, timeout=120)


@pytest.mark.figures   # the report's figures
def test_aero_step_csv_end_to_end(tmp_path) -> None:
    csv = tmp_path / "aero.csv"
    _aero_csv(csv, 8.0)
    base = tmp_path / "paper-250hz.toml"
    PRESETS["paper"].replace(control_rate_hz=RATE, name="paper-250hz").save(base)
    out, summary, report = tmp_path / "aero.toml", tmp_path / "s.json", tmp_path / "rep"
    rc = heli2dof(["calibrate", str(csv), "--params", str(base), "--lock", "yaw",
                   "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle",
                   "--out", str(out), "--summary", str(summary), "--report", str(report),
                   "--holdout", "0.2", "--starts", "2", "--quiet"])
    assert rc == 0
    s = json.loads(summary.read_text())
    assert set(s) == SUMMARY_KEYS and s["lock"] == "yaw" and s["logs"] == [str(csv)]
    assert s["fit_percent"]["pitch"] >= 95.0
    assert s["holdout"]["fit_percent"]["pitch"] is not None
    assert s["base_fit_percent"]["pitch"] < 50.0
    fitted = load_params(out)
    assert "aero.csv" in fitted.source and fitted.h > 0
    Twin(out, lock="yaw")                                      # loads where the twin does
    assert (report / "report.md").read_text().count("| h |") == 1
    assert (report / "aero.angles.png").stat().st_size > 10_000
    assert (report / "aero.fit.rrd").stat().st_size > 1000


@pytest.mark.network   # a served lockstep rig on loopback
def test_rrd_from_a_mavlink_lockstep_rig_is_calibrated(tmp_path) -> None:
    from twin.hal.loopback import serve_in_process

    rrd = tmp_path / "rig.rrd"
    with serve_in_process("--lockstep", "--lock", "yaw", "--params", "quanser-heli") as rig:
        assert heli2dof(["simulate", "--rig", rig.uri, "--params", "quanser-heli",
                         "--controller", "excitation", "--excitation", "prbs",
                         "--amplitude", "6", "0", "--offset", "8", "0", "--lock", "yaw",
                         "--duration", "2.5", "--rrd", str(rrd), "--quiet"]) == 0
    lg = read_log(rrd, PRESETS["quanser-heli"])
    assert lg.lock == "yaw" and lg.measured_axes == (0,)
    assert np.ptp(lg.u[:, 0]) > 1.0 and np.ptp(lg.y[:, 0]) > 0.05
    summary = tmp_path / "s.json"
    assert heli2dof(["calibrate", str(rrd), "--params", "quanser-heli", "--fit", "Dp,h",
                     "--out", str(tmp_path / "f.toml"), "--summary", str(summary),
                     "--report", str(tmp_path / "rep"), "--starts", "1", "--quiet"]) == 0
    fit = load_recording(tmp_path / "rep" / "rig.fit.rrd")   # a heli2dof recording
    assert fit.meta["resim_of"]["path"] == str(rrd) and fit.meta["lock"] == "yaw"
    assert np.nanmax(np.abs(fit.signal("/tracking/yaw:true"))) < 1e-6   # still clamped
    s = json.loads(summary.read_text())
    # the served twin is the base itself: the fit stays at the base and fits exactly
    assert s["fit_percent"]["pitch"] > 99.0
    assert s["parameters"]["Dp"]["value"] == pytest.approx(0.8, rel=0.02)


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> Path:
    lines = [",".join(header)] + [",".join(f"{v:.9g}" for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good(n: int = 3000) -> np.ndarray:
    t = np.arange(n) * 1e-3
    return np.column_stack([t, np.full(n, 10.0), 0.2 * np.sin(t)])


COLS = "time=t,Vp=v,theta=a"


@pytest.mark.parametrize("case, mutate, columns, words", [
    ("missing column", lambda d: d, "time=t,Vp=v,theta=angle", ["'angle'", "not found"]),
    ("misnamed role", lambda d: d, "time=t,Vq=v,theta=a", ["unknown role", "'Vq'"]),
    ("time not increasing", lambda d: (d.__setitem__((100, 0), d[98, 0]), d)[1], COLS,
     ["'t'", "not increasing"]),
    ("time unevenly spaced", lambda d: (d.__setitem__((slice(200, None), 0),
                                                      d[200:, 0] + 0.01), d)[1], COLS,
     ["'t'", "not evenly spaced"]),
    ("NaN", lambda d: (d.__setitem__((50, 2), np.nan), d)[1], COLS, ["'a'", "NaN"]),
    ("too short", lambda d: d[:500], COLS, ["'t'", "too short"]),
    ("degrees", lambda d: (d.__setitem__((slice(None), 2), np.degrees(d[:, 2])), d)[1], COLS,
     ["'a'", "degrees"]),
    ("beyond voltage limits", lambda d: (d.__setitem__((slice(None), 1), 30.0), d)[1], COLS,
     ["'v'", "24 V"]),
])
def test_bad_logs_name_the_file_and_column(tmp_path, capsys, case, mutate, columns,
                                           words) -> None:
    path = _write_csv(tmp_path / "bad.csv", ["t", "v", "a"], mutate(_good()))
    rc = heli2dof(["calibrate", str(path), "--params", "quanser-heli", "--lock", "yaw",
                   "--columns", columns, "--out", str(tmp_path / "x.toml")])
    err = capsys.readouterr().err
    assert rc == 2, case
    assert err.startswith("heli2dof calibrate: error: ") and "Traceback" not in err
    if "role" not in words[0]:
        assert "bad.csv" in err
    for w in words:
        assert w in err, (case, err)
    assert not (tmp_path / "x.toml").exists()


def test_bad_files_and_formats(tmp_path, capsys) -> None:
    cases = {
        "nofile.csv": ("no such file",),
        "log.txt": ("unknown log format",),
    }
    (tmp_path / "log.txt").write_text("x")
    for name, words in cases.items():
        rc = heli2dof(["calibrate", str(tmp_path / name), "--params", "paper",
                       "--columns", COLS, "--out", str(tmp_path / "x.toml")])
        err = capsys.readouterr().err
        assert rc == 2 and name in err and all(w in err for w in words), err
    (tmp_path / "junk.rrd").write_bytes(b"not a recording")
    rc = heli2dof(["calibrate", str(tmp_path / "junk.rrd"), "--params", "paper",
                   "--out", str(tmp_path / "x.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "junk.rrd" in err and "Traceback" not in err


def test_mat_log_rows_by_index(tmp_path) -> None:
    scipy_io = pytest.importorskip("scipy.io")
    d = _good().T                                 # QUARC To File: row 0 time
    scipy_io.savemat(tmp_path / "run.mat", {"data": d})
    lg = read_log(tmp_path / "run.mat", PRESETS["quanser-heli"],
                  columns={"time": "0", "Vp": "1", "theta": "2"}, lock="yaw")
    assert lg.n == d.shape[1] and np.allclose(lg.y[:, 0], d[2])
    with pytest.raises(LogError, match="rows 0..2"):
        read_log(tmp_path / "run.mat", PRESETS["quanser-heli"],
                 columns={"time": "0", "Vp": "1", "theta": "5"}, lock="yaw")


def test_a_log_past_the_base_stops_widens_them() -> None:
    from twin.cli.calibrate import _stops_for

    t = np.arange(3000) * 1e-3
    lg = ExperimentLog(Path("swing.csv"), t, np.full((3000, 2), 10.0),
                       np.column_stack([0.9 * np.sin(t), np.full(3000, np.nan)]), "yaw")
    notes: list[str] = []
    base = PRESETS["paper"]
    wide = _stops_for(base, [lg], notes.append)
    peak = float(np.max(np.abs(lg.y[:, 0])))
    assert wide.pitch_max == pytest.approx(peak + np.radians(5)) and wide.pitch_min <= -0.98
    assert notes and "past the base's pitch stops" in notes[0]
    assert _stops_for(base, [lg.head(10)], notes.append) is base   # within the stops


def test_a_base_resting_on_its_lower_stop_keeps_it_for_a_rising_log() -> None:
    """Unit D's log frame (pitch_min = rest = 0): a step that rises from the stop is within
    it; only the exceeded side of an asymmetric base is widened."""
    from twin.cli.calibrate import _stops_for

    t = np.arange(3000) * 1e-3
    base = PRESETS["quanser-aero2"].replace(pitch_min=0.0, rest_pitch=0.0, pitch_max=1.55)
    rise = ExperimentLog(Path("step.csv"), t, np.full((3000, 2), 8.0),
                         np.column_stack([0.8 * t / 3.0, np.full(3000, np.nan)]), "yaw")
    assert _stops_for(base, [rise], print) is base
    low = base.replace(pitch_max=0.5)
    wide = _stops_for(low, [rise], print)
    assert wide.pitch_min == 0.0 and wide.pitch_max == pytest.approx(0.8 + np.radians(5), abs=1e-3)


def test_the_report_without_matplotlib_has_no_figures_but_everything_else(
        tmp_path, monkeypatch, capsys) -> None:
    """A plain ``pip install .`` has no matplotlib: the report keeps its text and overlay."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else real(name, *a))
    rng = np.random.default_rng(5)
    u = _profile("prbs", (6.0, 0.0), (8.0, 0.0), 3.0, 2)
    lg = _log(_base().replace(Dp=0.9), "yaw", u, rng)
    path = _write_csv(tmp_path / "short.csv", ["t", "v", "a"],
                      np.column_stack([lg.t, lg.u[:, 0], lg.y[:, 0]]))
    base = tmp_path / "heli-250hz.toml"
    _base().save(base)
    rc = heli2dof(["calibrate", str(path), "--params", str(base), "--lock", "yaw",
                   "--columns", COLS, "--fit", "Dp", "--starts", "1", "--out",
                   str(tmp_path / "f.toml"), "--report", str(tmp_path / "rep"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0 and "matplotlib is not installed" in err and "Traceback" not in err
    assert (tmp_path / "rep" / "report.md").read_text().count("heli2dof[figures]") == 1
    assert (tmp_path / "rep" / "short.fit.rrd").stat().st_size > 1000
    assert not list((tmp_path / "rep").glob("*.png"))
