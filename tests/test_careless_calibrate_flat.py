"""``calibrate --start`` past the last motion of a log: refused, naming when it last moves.

Before: ``calibrate finn_aero_ol_pitch_pulse.csv.gz --start 27 --score-only`` (the beam
rests from about 24.4 s on, the encoder on one count) printed ``pitch    nan %`` and exit
0, and the same without ``--score-only`` fitted numbers the log cannot hold (L = 3e-25,
budgets of 1e19 %) with fit "—". A log here of the same shape: a decaying swing that
stops dead at 4 s.
"""

from __future__ import annotations

import json
import math

import pytest
from _support import cli_error

from twin.cli.main import main

COLS = "time=time,Vp=pitch_voltage,theta=pitch_angle"


def _swing_then_rest(tmp_path, rest_s=4.0, seconds=8.0, rate_hz=500.0, yaw=False):
    """A pitch-only (or pitch and yaw) open-loop log: a swing quantised to 2048 counts/rev
    that decays and rests at 0 from ``rest_s`` on; yaw (if asked) a slow ramp."""
    q = 2 * math.pi / 2048
    head = "time,pitch_voltage,pitch_angle" + (",yaw_voltage,yaw_angle" if yaw else "")
    lines = [head]
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        th = 0.3 * math.exp(-t) * math.cos(5 * t) if t < rest_s else 0.0
        row = f"{t!r},0,{q * round(th / q)!r}"
        if yaw:
            row += f",0,{0.01 * t!r}"
        lines.append(row)
    path = tmp_path / "swing.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("mode", [["--score-only"], ["--out", "fitted.toml"]])
def test_a_start_after_the_last_motion_is_refused(tmp_path, capsys, mode):
    log = _swing_then_rest(tmp_path)
    out = [m if m != "fitted.toml" else str(tmp_path / m) for m in mode]
    line = cli_error(["calibrate", str(log), "--params", "quanser-aero", "--lock", "yaw",
                      "--columns", COLS, "--start", "5", *out], capsys)
    assert line.startswith(f"heli2dof calibrate: error: {log}: nothing moves from --start "
                           "5 s: pitch (all 0 rad) over 1500 samples, so there is nothing "
                           "to fit or score; the log's outputs last change at t = "), line
    last = float(line.split("last change at t = ")[1].split(" s")[0])
    assert 0.0 < last <= 4.0
    assert not (tmp_path / "fitted.toml").exists()


def test_a_start_before_it_scores(tmp_path, capsys):
    log = _swing_then_rest(tmp_path)
    summary = tmp_path / "s.json"
    code = main(["calibrate", str(log), "--params", "quanser-aero", "--lock", "yaw",
                 "--columns", COLS, "--start", "1", "--score-only", "--summary", str(summary)])
    out = capsys.readouterr().out
    assert code == 0 and "nan" not in out
    assert isinstance(json.loads(summary.read_text())["logs"][0]["pitch"], float)


def test_one_flat_output_of_two_is_a_warning_and_no_nan(tmp_path, capsys):
    log = _swing_then_rest(tmp_path, yaw=True)
    summary = tmp_path / "s.json"
    code = main(["calibrate", str(log), "--params", "quanser-aero", "--start", "5",
                 "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle,Vy=yaw_voltage,"
                 "psi=yaw_angle", "--score-only", "--summary", str(summary)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert (f"heli2dof calibrate: warning: {log}: pitch does not move from --start 5 s "
            "(1500 samples, all 0 rad): its fit % is undefined (shown as —)") in err
    assert "nan" not in out and "pitch    — " in out
    assert json.loads(summary.read_text())["logs"][0]["pitch"] is None   # JSON, not NaN


def _rest_then_swing(tmp_path, rest_s=4.0, seconds=8.0, rate_hz=500.0):
    """A pitch log at rest until ``rest_s``, then a decaying swing (a pulse late in it)."""
    q = 2 * math.pi / 2048
    lines = ["time,pitch_voltage,pitch_angle"]
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        s = t - rest_s
        th = 0.3 * math.exp(-s) * math.sin(5 * s) if s > 0 else 0.0
        lines.append(f"{t!r},0,{q * round(th / q)!r}")
    path = tmp_path / "late.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("holdout, said", [
    ("0.99", "--holdout 0.99 leaves 0.078 s of the log to fit; a fit needs at least 2 s"),
    ("0.6", "--holdout 0.6 leaves the first 3.2 s to fit, and nothing moves there: pitch "
            "(all 0 rad); the log moves later (a smaller --holdout keeps some of it)")])
def test_a_holdout_that_leaves_nothing_to_fit_is_refused(tmp_path, capsys, holdout, said):
    """``--holdout 0.99`` on the 30 s pitch pulse fitted its first 0.3 s, the beam at rest
    before the pulse: fit "—", L = -3e-24 "fitted", exit 0."""
    log = _rest_then_swing(tmp_path)
    line = cli_error(["calibrate", str(log), "--params", "quanser-aero", "--lock", "yaw",
                      "--columns", COLS, "--holdout", holdout, "--out",
                      str(tmp_path / "f.toml")], capsys)
    assert line == f"heli2dof calibrate: error: {log}: {said}", line
