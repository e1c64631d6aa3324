"""Unit D (a Quanser AERO 2, pitch only): the published pair of files, one parameter set for
both of its public logs (docs/calibration.md, section 9, "Unit D"). The logs are third-party
data and not in the project: the scoring tests skip when ``../shared/data/aero`` is absent."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from twin.cli.main import main as heli2dof
from twin.plant.params import HeliParams, load_params

ROOT = Path(__file__).resolve().parents[1]
#: ../shared/data/aero beside the project (or beside the worktrees' folder)
DATA = next((p for p in (ROOT.parent / "shared" / "data" / "aero",
                         ROOT.parent.parent / "shared" / "data" / "aero") if p.is_dir()),
            ROOT.parent / "shared" / "data" / "aero")
UNIT_D = ROOT / "docs" / "calibration" / "quanser-aero2-unitD.toml"
WEIGHT = ROOT / "docs" / "calibration" / "quanser-aero2-unitD-weight.toml"
STEP_8V = "dondi_aero2_1dof_step8V_noweight.csv.gz"
STEP_4V = "dondi_aero2_1dof_step4V_weight11g74.csv.gz"
#: what the weight (11.74 g at an offset no document gives) and the log frames may change
#: docs/calibration.md, unit D: both steps through `heli2dof calibrate --score-only`
PITCH_8V, SPEED_8V, PITCH_4V, SPEED_4V = 58.8, 78.4, 74.2, 72.3
WEIGHT_FIELDS = {"m", "L", "h", "Jp", "pitch_min", "rest_pitch", "name", "source"}


def test_the_two_unit_d_files_are_one_parameter_set() -> None:
    """The weight file differs from the unit D file only by the weight (mass, centre of mass,
    its inertia about the hinge) and the log frame: every rotor, friction and drag constant is
    shared, so a held-out step of either kind is predicted by the same fit."""
    a, b = load_params(UNIT_D), load_params(WEIGHT)
    differ = {f.name for f in dataclasses.fields(HeliParams)
              if getattr(a, f.name) != getattr(b, f.name)}
    assert differ <= WEIGHT_FIELDS, differ - WEIGHT_FIELDS
    assert b.m - a.m == pytest.approx(0.01174, abs=1e-9)


@pytest.mark.slow
@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_unit_d_files_score_both_logs_as_documented(tmp_path) -> None:
    s = tmp_path / "score.json"
    assert heli2dof(["calibrate", str(DATA / STEP_8V), "--params", str(UNIT_D), "--lock", "yaw",
                     "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle,wp=m0_speed_rad_s",
                     "--score-only", "--summary", str(s)]) == 0
    row = json.loads(s.read_text())["logs"][0]
    assert row["pitch"] == pytest.approx(PITCH_8V, abs=0.1)
    assert row["wp"] == pytest.approx(SPEED_8V, abs=0.1)
    # the weight log in the weight file's level frame: its rest is 1.094 rad below level
    assert heli2dof(["calibrate", str(DATA / STEP_4V), "--params", str(WEIGHT), "--lock", "yaw",
                     "--columns",
                     "time=time,Vp=pitch_voltage,theta=pitch_angle@-1.094,wp=m0_speed_rad_s",
                     "--score-only", "--summary", str(s)]) == 0
    row = json.loads(s.read_text())["logs"][0]
    assert row["pitch"] == pytest.approx(PITCH_4V, abs=0.1)
    assert row["wp"] == pytest.approx(SPEED_4V, abs=0.1)
