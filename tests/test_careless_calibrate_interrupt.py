"""``calibrate`` stopped in its fit (Ctrl-C) or refused by it: what is left behind.

Before: Ctrl-C during the fit printed only "stopped (SIGINT)" and left the ``--report``
folder it had made, empty; so did a fit that refused its inputs after the outputs were
checked (``--fit`` of a parameter the base cannot fit).
"""

from __future__ import annotations

import math

import pytest

import twin.calibration.calibrate
from twin.cli.main import main

COLS = "time=time,Vp=pitch_voltage,theta=pitch_angle"


def _log(tmp_path):
    lines = ["time,pitch_voltage,pitch_angle"]
    q = 2 * math.pi / 2048
    for k in range(1500):
        t = k / 500
        lines.append(f"{t!r},0,{q * round(0.3 * math.exp(-t) * math.cos(5 * t) / q)!r}")
    path = tmp_path / "swing.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _args(tmp_path, *extra):
    return ["calibrate", str(_log(tmp_path)), "--params", "quanser-aero", "--lock", "yaw",
            "--columns", COLS, "--out", str(tmp_path / "fit.toml"), "--summary",
            str(tmp_path / "fit.json"), "--report", str(tmp_path / "report"), "--quiet",
            *extra]


def test_ctrl_c_in_the_fit_says_nothing_was_written_and_leaves_no_folder(tmp_path, capsys,
                                                                         monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(twin.calibration.calibrate, "calibrate", interrupted)
    code = main(_args(tmp_path))
    err = capsys.readouterr().err
    assert code == 130, err
    assert ("heli2dof calibrate: interrupted during the fit: nothing written (the fitted "
            "file, the summary and the report are written when it ends; an earlier one is "
            "left as it was)") in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swing.csv"]


def test_a_fit_that_refuses_leaves_no_empty_report_folder(tmp_path, capsys):
    code = main(_args(tmp_path, "--fit", "Kpp"))     # an ideal structure's gain
    err = capsys.readouterr().err
    assert code == 2 and "--fit: cannot fit Kpp" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swing.csv"]


def test_a_report_folder_that_was_there_stays(tmp_path, capsys):
    (tmp_path / "report").mkdir()
    code = main(_args(tmp_path, "--fit", "Kpp"))
    assert code == 2
    assert (tmp_path / "report").is_dir()
    capsys.readouterr()


@pytest.mark.parametrize("flag", ["--start", "--fit"])
def test_refusals_before_the_fit_leave_nothing(tmp_path, capsys, flag):
    value = "2.9" if flag == "--start" else "Jp,Jp"
    assert main(_args(tmp_path, flag, value)) == 2
    capsys.readouterr()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swing.csv"]
