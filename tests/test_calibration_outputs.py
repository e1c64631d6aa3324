"""``heli2dof calibrate`` refuses, before it fits, an output that would overwrite an input.

A careless user who points ``--summary`` (or ``--out``, or a file of ``--report``) at the log
being fitted, or at another output, loses that log minutes later, when the fit writes. Like
``validate``, calibrate checks every output path against its inputs first.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import pytest

from twin.cli.calibrate import _check_outputs
from twin.cli.main import main as heli2dof
from twin.cli.parsing import CommandError

COLUMNS = "time=time,Vp=pitch_voltage,theta=pitch_angle"


def _step_csv(path: Path) -> Path:
    """A 5 s pitch step log (CSV, SI units), long enough for the base's time constant."""
    time_s = np.arange(0.0, 5.0, 0.001)
    volts = np.where(time_s > 0.5, 5.0, 0.0)
    theta = -0.7 + 0.1 * (1.0 - np.exp(-np.maximum(time_s - 0.5, 0.0)))
    np.savetxt(path, np.c_[time_s, volts, theta], delimiter=",", comments="",
               header="time,pitch_voltage,pitch_angle")
    return path


def _calibrate(log: Path, *extra: str) -> list[str]:
    return ["calibrate", str(log), "--params", "paper", "--lock", "yaw", "--columns", COLUMNS,
            "--quiet", *extra]


@pytest.mark.parametrize("case", ["summary is the log", "summary links to the log",
                                  "summary is a hard link", "out is the summary",
                                  "score-only summary"])
def test_an_output_that_would_overwrite_an_input_is_refused_before_the_fit(
        tmp_path, capsys, case) -> None:
    log = _step_csv(tmp_path / "step.csv")
    out = str(tmp_path / "fit.toml")
    link = tmp_path / "link.json"
    if case == "summary links to the log":
        link.symlink_to(log)
    elif case == "summary is a hard link":
        os.link(log, link)
    args, blamed = {
        "summary is the log": (["--out", out, "--summary", str(log)], "the LOG"),
        "summary links to the log": (["--out", out, "--summary", str(link)], "the LOG"),
        "summary is a hard link": (["--out", out, "--summary", str(link)], "the LOG"),
        "out is the summary": (["--out", out, "--summary", out], "the --out file"),
        "score-only summary": (["--score-only", "--summary", str(log)], "the LOG"),
    }[case]
    before, mtime = log.read_bytes(), log.stat().st_mtime_ns
    code = heli2dof(_calibrate(log, *args))
    err = capsys.readouterr().err
    assert code == 2
    assert "would overwrite" in err and blamed in err and err.count("\n") == 1, err
    assert log.read_bytes() == before and log.stat().st_mtime_ns == mtime
    assert not (tmp_path / "fit.toml").exists()      # nothing was fitted or written


def test_a_report_folder_that_holds_a_log_of_the_report_s_names_is_refused(tmp_path) -> None:
    """The report writes ``<log stem>.fit.rrd`` per log: given the last report's
    ``run.fit.rrd`` beside ``run.rrd`` as logs, ``--report`` of that folder would overwrite
    the first with the second's re-simulation."""
    logs = [tmp_path / "run.rrd", tmp_path / "run.fit.rrd"]
    for p in logs:
        p.write_bytes(b"recorded")
    args = argparse.Namespace(logs=logs, out=tmp_path / "fit.toml", summary=None,
                              report=tmp_path)
    with pytest.raises(CommandError, match=r"--report .*: its run\.fit\.rrd would overwrite "
                                           r"the LOG .*run\.fit\.rrd"):
        _check_outputs(args)
    _check_outputs(argparse.Namespace(logs=logs, out=tmp_path / "fit.toml", summary=None,
                                      report=tmp_path / "report"))
    assert [p.read_bytes() for p in logs] == [b"recorded"] * 2


@pytest.mark.parametrize("seed", ["-1", "1.5", "abc", str(2**63), "1" + "0" * 40])
def test_a_seed_that_is_no_integer_in_range_is_refused_at_parse(tmp_path, capsys,
                                                                seed) -> None:
    """``--seed`` must be an integer in 0..2**63 - 1 (numpy's own "expected non-negative
    integer" reached the user before, after the logs were read; a huge one passed)."""
    log = _step_csv(tmp_path / "step.csv")
    with pytest.raises(SystemExit) as exc:
        heli2dof(_calibrate(log, "--out", str(tmp_path / "fit.toml"), f"--seed={seed}"))
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "argument --seed: must be an integer in 0..2**63 - 1" in err and seed[:20] in err
    assert not (tmp_path / "fit.toml").exists()


def test_the_library_checks_the_seed_by_type_and_range() -> None:
    from twin.calibration.fit import SEED_MAX, check_seed

    assert check_seed(0) == 0 and check_seed(np.int64(7)) == 7 and check_seed(SEED_MAX)
    for bad in (1.0, "3", True, None):
        with pytest.raises(TypeError, match="seed must be an integer"):
            check_seed(bad)
    for bad in (-1, SEED_MAX + 1):
        with pytest.raises(ValueError, match="seed must be an integer in 0.."):
            check_seed(bad)
