"""Long but valid-looking runs: refused up front with one line naming the option (or the
log's column) and the bound, instead of running for days, silently.

- ``calibrate --starts 1000000000`` drew a billion starting points before the first ran;
- ``sweep --duration 1e9`` (and ``tune``) ran 1e12 control steps per rig, printing nothing;
- a log whose time column is in ms (a 500 Hz log stepping by 2.0) ran as a 0.5 Hz
  experiment thousands of seconds long.
"""

from __future__ import annotations

import pytest
from _support import cli_error

LOG = "pulse.csv"   # calibrate refuses --starts before it reads a log


@pytest.mark.parametrize("starts", ["1000000000", "1e9", "257"])
def test_calibrate_refuses_more_starts_than_its_bound(capsys, starts):
    line = cli_error(["calibrate", LOG, "--params", "quanser-aero", "--starts", starts,
                      "--score-only"], capsys)
    assert "argument --starts: must be at most 256" in line and repr(starts) in line


def test_calibrate_takes_the_bound_itself():
    from twin.cli.calibrate import MAX_STARTS, _starts

    assert _starts(str(MAX_STARTS)) == MAX_STARTS == 256 and _starts("1") == 1


@pytest.mark.parametrize("command", [
    ["sweep", "--controller", "pid", "-n", "2", "--out", "{t}/sweep", "--quiet", "--no-plots"],
    ["tune", "--controller", "pid", "--trials", "1", "--out", "{t}/tune"]],
    ids=["sweep", "tune"])
@pytest.mark.parametrize("duration", ["1e9", "3600.5"])
def test_a_sweep_refuses_runs_longer_than_its_bound(command, duration, tmp_path, capsys):
    args = [a.format(t=tmp_path) for a in command] + ["--duration", duration]
    line = cli_error(args, capsys)
    assert f"--duration {float(duration):g} s is longer than a sweep's run may be (3600 s)" \
        in line and "heli2dof simulate" in line
    assert list(tmp_path.iterdir()) == []           # nothing written


def test_a_sweep_of_the_bound_itself_is_taken():
    from types import SimpleNamespace

    from twin.cli.sweep import MAX_SWEEP_RUN_S, check_run_length

    spec = SimpleNamespace(duration=MAX_SWEEP_RUN_S, n=2, nominal=lambda: _paper())
    assert check_run_length(spec) == 3_600_000


def _paper():
    from twin.plant.params import PRESETS

    return PRESETS["paper"]


def _log_in_ms(tmp_path, rate_hz=500.0, seconds=3.0):
    """A closed-loop log at ``rate_hz`` whose time column is in milliseconds."""
    lines = ["time,pitch_voltage,yaw_voltage,pitch_angle,yaw_angle,pitch_ref,yaw_ref"]
    for k in range(int(seconds * rate_hz)):
        lines.append(f"{1e3 * k / rate_hz!r},0,0,0,0,0,0")
    path = tmp_path / "cl_ms.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


COLS = ("Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle,"
        "pitch_ref=pitch_ref,yaw_ref=yaw_ref")
OPEN_LOOP_COLS = COLS.split(",pitch_ref")[0]


@pytest.mark.parametrize("command", [
    ["validate", "--controller", "pid", "--params", "quanser-aero"],
    ["calibrate", "--params", "quanser-aero", "--score-only"]], ids=["validate", "calibrate"])
def test_a_time_column_in_ms_is_named_with_its_unit(tmp_path, capsys, command):
    log = _log_in_ms(tmp_path)
    cols = COLS if command[0] == "validate" else OPEN_LOOP_COLS   # calibrate: no references
    line = cli_error([command[0], str(log), *command[1:], "--columns", f"time=time,{cols}"],
                     capsys)
    assert "column 'time' (time) steps by 2 (median)" in line
    assert "a 0.5 Hz log" in line and "a 500 Hz one" in line
    assert "--columns time=time:ms" in line


def test_the_same_log_declared_in_ms_or_s_is_read(tmp_path):
    from twin.calibration.logs import parse_columns, read_log
    from twin.plant.params import PRESETS

    log = _log_in_ms(tmp_path)
    got = read_log(log, PRESETS["quanser-aero"],
                   columns=parse_columns(f"time=time:ms,{OPEN_LOOP_COLS}"))
    assert got.period == pytest.approx(0.002) and got.n == 1500
    slow = read_log(log, PRESETS["quanser-aero"],      # declared: taken as said
                    columns=parse_columns(f"time=time:s,{OPEN_LOOP_COLS}"))
    assert slow.period == pytest.approx(2.0)


@pytest.mark.parametrize("holdout", ["nan", "1", "-0.5", "inf"])
def test_calibrate_refuses_a_holdout_outside_a_fraction(capsys, holdout):
    """(``--score-only`` took ``--holdout nan`` and ignored it.)"""
    line = cli_error(["calibrate", LOG, "--params", "quanser-aero", "--holdout", holdout,
                      "--score-only"], capsys)
    assert f"argument --holdout: must be a fraction in [0, 1), got {holdout!r}" in line


def test_calibrate_refuses_a_start_that_leaves_too_little(tmp_path, capsys):
    """``--start 29.99`` on a 30 s log left 5 samples and scored them 'nan %', exit 0."""
    lines = ["time,pitch_voltage,pitch_angle"] + [
        f"{k / 500!r},{5.0 if k > 500 else 0.0},{-0.7 + 1e-4 * k}" for k in range(1500)]
    log = tmp_path / "step.csv"
    log.write_text("\n".join(lines) + "\n")
    line = cli_error(["calibrate", str(log), "--params", "quanser-aero", "--columns",
                      "time=time,Vp=pitch_voltage,theta=pitch_angle", "--score-only",
                      "--start", "2.5"], capsys)
    assert f"{log}: --start 2.5 s leaves 0.498 s of the log; a fit needs at least 2 s" in line
