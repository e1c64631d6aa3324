"""The outside judge's one line per log kind (tools/heldout.py judge; docs/calibration.md
section 9, "A held-out log of unit F or unit D: the judge's commands"): the columns are the
README's, a unit D log is read in the frame its file and the preset hold, and the score
printed is the one the docs state. The real logs are third-party data and not in the
project: the tests that read them skip when ``../shared/data/aero`` is absent."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.cli.main import main as heli2dof

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import heldout  # noqa: E402  (tools/heldout.py)

sys.path.remove(str(ROOT / "tools"))
DATA = heldout.default_data()
D8 = DATA / "dondi_aero2_1dof_step8V_noweight.csv.gz"
D4 = DATA / "dondi_aero2_1dof_step4V_weight11g74.csv.gz"
HAVE_D = D8.exists() and D4.exists()
DOC = (ROOT / "docs" / "calibration.md").read_text()


def _readme(name: str) -> str:
    m = re.search(rf"^{name}=(\S+)", (ROOT / "README.md").read_text(), re.M)
    assert m, f"README.md lost its {name}= line"
    return m.group(1)


def _arg(cmd: tuple, flag: str) -> str:
    """The value after ``flag`` in one of judge_commands' commands."""
    argv = cmd[1]
    return argv[argv.index(flag) + 1]


def test_the_judges_columns_are_the_readmes():
    assert heldout.UNIT_F_COLUMNS == _readme("C2")
    assert heldout.UNIT_D_COLUMNS == _readme("C1")


def _step_csv(path: Path, *, rest: float, rise: float) -> None:
    """A unit D-like log: at rest (accelerometer at ``rest`` from level), then a rise."""
    t = np.arange(0.0, 2.0, 0.002)
    theta = np.where(t < 0.5, 0.0, rise * (1 - np.exp(-(t - 0.5) / 0.2)))
    x, z = 9.81 * math.sin(rest), 9.81 * math.cos(rest)
    rows = np.column_stack([t, np.full_like(t, 4.0), theta, np.full_like(t, 50.0),
                            np.full_like(t, x), np.full_like(t, z)])
    header = "time,pitch_voltage,pitch_angle,m0_speed_rad_s,x_acc,z_acc"
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.9g")


def test_a_beam_that_rises_past_the_travel_is_fitted_in_the_level_frame(tmp_path):
    low, high, other = tmp_path / "low.csv", tmp_path / "high.csv", tmp_path / "other.csv"
    _step_csv(low, rest=-0.844, rise=0.9)
    _step_csv(other, rest=-0.7, rise=0.9)
    _step_csv(high, rest=-1.05, rise=1.5)
    assert heldout.rest_from_level(high) == pytest.approx(-1.05, abs=1e-9)
    assert heldout.pitch_rise(high, heldout.UNIT_D_COLUMNS) == pytest.approx(1.5, rel=1e-3)
    cmds, notes = heldout.judge_commands("unit-d", low, tmp_path)
    assert not notes and [_arg(c, "--lock") for c in cmds] == ["yaw"] * 3
    assert all(heldout.UNIT_D_COLUMNS in c[1] for c in cmds)           # as recorded
    assert "--score-only" in cmds[0][1]
    assert _arg(cmds[0], "--params") == "docs/calibration/quanser-aero2-unitD.toml"
    _, notes = heldout.judge_commands("unit-d", other, tmp_path)   # another rest: said so
    assert len(notes) == 1 and "-0.700 rad from level" in notes[0]
    cmds, notes = heldout.judge_commands("unit-d", high, tmp_path)
    # the unweighted file's travel cannot hold it: no score, and the fit reads it shifted
    assert len(cmds) == 2 and any("--weight" in n for n in notes)
    assert all("theta=pitch_angle@-1.050," in _arg(c, "--columns") for c in cmds)
    cmds, _ = heldout.judge_commands("unit-d", high, tmp_path, weight=True, rest=-1.1)
    assert _arg(cmds[0], "--params") == "docs/calibration/quanser-aero2-unitD-weight.toml"
    assert all("theta=pitch_angle@-1.100," in _arg(c, "--columns") for c in cmds)
    with pytest.raises(SystemExit, match="no column"):
        heldout.judge_commands("unit-d", high, tmp_path, columns="time=time,theta=angle")


def test_a_missing_log_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        heldout.main(["judge", "unit-d", str(tmp_path / "nope.csv"), "--dry-run"])
    assert exc.value.code == 2 and "nope.csv: no such log" in capsys.readouterr().err


def test_a_unit_f_log_takes_the_published_file_and_the_preset(tmp_path):
    log = tmp_path / "f.csv"
    cmds, notes = heldout.judge_commands("unit-f", log, tmp_path)   # no read: no file needed
    assert not notes and len(cmds) == 3 and all("--lock" not in c[1] for c in cmds)
    assert _arg(cmds[0], "--params") == "docs/calibration/quanser-aero-unitF.toml"
    assert _arg(cmds[1], "--params") == "quanser-aero"
    assert _arg(cmds[2], "--params") == _arg(cmds[1], "--out") == str(tmp_path / "f-fit.toml")


@pytest.mark.skipif(not HAVE_D, reason="../shared/data/aero is absent")
def test_unit_ds_logs_get_the_docs_recipe():
    """The frame the tool picks is the one the docs' single-log recipe used on each log."""
    cmds, _ = heldout.judge_commands("unit-d", D4, Path("w"), weight=True)
    cols = _arg(cmds[1], "--columns")
    assert cols == "time=time,Vp=pitch_voltage,theta=pitch_angle@-1.094,wp=m0_speed_rad_s"
    assert f"--columns {cols}" in DOC.replace("\n    ", " ")
    cmds, notes = heldout.judge_commands("unit-d", D8, Path("w"), holdout=0.5)
    assert not notes and _arg(cmds[1], "--columns") == heldout.UNIT_D_COLUMNS
    assert _arg(cmds[1], "--holdout") == "0.5" and "--holdout" not in cmds[2][1]


@pytest.mark.skipif(not HAVE_D, reason="../shared/data/aero is absent")
def test_the_judges_score_of_unit_ds_8v_step_is_the_docs(tmp_path, monkeypatch):
    """The judge's first command, run as printed (from the project's folder), scores the
    8 V step as the docs' judge table says (63.5 %); without --lock yaw it would not."""
    monkeypatch.chdir(ROOT)
    cmds, _ = heldout.judge_commands("unit-d", D8, tmp_path)
    what, argv, summary = cmds[0]
    assert heli2dof([*argv[1:], "--quiet", "--summary", str(summary)]) == 0
    got = heldout._judged_figures(json.loads(summary.read_text()))
    row = re.search(r"^\| unit D: the 8 V step, no weight \(89 s\) \| `quanser-aero2-unitD\.toml`, "
                    r"`--score-only` \| \*\*([0-9.]+)\*\* \| ([0-9.]+) \|", DOC, re.M)
    assert row, "the judge's table lost its unit D 8 V row"
    assert got["pitch"] == pytest.approx(float(row.group(1)), abs=0.05)
    assert got["wp"] == pytest.approx(float(row.group(2)), abs=0.05)
