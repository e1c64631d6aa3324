"""Held-out checks of unit F's published file (docs/calibration.md section 9, "Held-out
checks"): figures on logs a fit did not see, held above what was measured, so that a change
to the twin or the fit path that loses them fails. The logs are third-party data and not in
the project: these tests skip when ``../shared/data/aero`` is absent."""

from __future__ import annotations

import json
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
EXAMPLES = ROOT / "docs" / "examples"
PUBLISHED = ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"
# the earlier published file (the main rotor's drag assumed the tail's): the closed-loop log is
# held out for it only; the published file took its main-rotor scale from that log
EQUALDRAG = ROOT / "docs" / "calibration" / "quanser-aero-unitF-equaldrag.toml"


@pytest.mark.skipif(not HAVE_DATA, reason="../shared/data/aero is absent")
def test_the_equal_drag_file_predicts_the_closed_loop_log_it_never_saw(tmp_path, monkeypatch):
    """The closed-loop PD log (both axes free, both rotors driven both ways) is in no fit of
    the earlier published file (-equaldrag); validate reads it as it lies (.csv.gz).
    Measured 97.9 / 94.7 %."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    out = tmp_path / "v.json"
    assert heli2dof(["validate", str(DATA / heldout.CL_FILE), "--params", str(EQUALDRAG),
                     "--controller", "aero_pd_plugin:AeroPD", "--no-backlash",
                     "--columns", heldout.CL_COLUMNS, "--summary", str(out)]) == 0
    axes = json.loads(out.read_text())["axes"]
    assert axes["pitch"]["angle_fit_pct"] > 96.0
    assert axes["yaw"]["angle_fit_pct"] > 93.0
    sys.modules.pop("aero_pd_plugin", None)


def _calibrate(tmp_path, key: str, params: str, *extra: str) -> tuple[dict, Path]:
    lg = heldout.BY_KEY[key]
    out, summary = tmp_path / f"{key}.toml", tmp_path / f"{key}.json"
    assert heli2dof(["calibrate", str(DATA / lg.file), "--params", params, "--lock", lg.lock,
                     "--start", f"{lg.start:g}", "--columns", lg.columns, *extra, "--quiet",
                     "--out", str(out), "--summary", str(summary)]) == 0
    return json.loads(summary.read_text()), out


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DATA, reason="../shared/data/aero is absent")
def test_a_new_both_free_log_alone_from_the_preset(tmp_path):
    """A lab's new log of unit F with both axes free (the zero-voltage free swing), fitted
    alone from the ``quanser-aero`` preset as the docs tell a user: 93.0 / 96.7 % and the
    principal axes' tilt of the published file (0.154 against 0.155). Before the collinear
    hold preferred a term at the floor of its box, Dp stayed at the preset's value: 77.1 %."""
    s, _ = _calibrate(tmp_path, "zf", "quanser-aero")
    assert s["fit_percent"]["pitch"] > 90.0 and s["fit_percent"]["yaw"] > 94.0
    assert 0.13 < s["parameters"]["beam_tilt"]["value"] < 0.18
    assert s["parameters"]["Dp"]["value"] < s["parameters"]["Dp"]["base"] / 2


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DATA, reason="../shared/data/aero is absent")
def test_a_time_split_of_the_pitch_pulse_predicts_its_tail(tmp_path):
    """The pitch pulse's first half fitted from the published file (--holdout 0.5): its
    kept-out tail is re-simulated to 88.1 %, the first half 99.3 % (110-180 s wall at load 8).
    From the earlier -equaldrag file 88.0 % (87.8 % before the collinear hold at the floor),
    the whole log 97.2 %: the yaw is locked, so the main motor's x 1.3 is nearly unseen."""
    s, _ = _calibrate(tmp_path, "pp", str(PUBLISHED), "--holdout", "0.5")
    assert s["holdout"]["fit_percent"]["pitch"] > 85.0


def test_terms_at_the_floor_of_their_box_are_the_ones_held_first():
    """The collinear hold's preference (twin/calibration/fit.py): on the preset, a Coulomb
    friction or an air drag at 0 (box from 0) drops out when held; the tilt and L (boxes of
    both signs) and a present damping are never taken for absent terms."""
    from twin.calibration.fit import _at_floor
    from twin.plant.params import load_params

    aero = load_params("quanser-aero")
    assert all(_at_floor(n, aero) for n in ("coulomb_pitch", "coulomb_yaw", "beam_drag_pitch",
                                            "beam_drag_yaw"))
    assert not any(_at_floor(n, aero) for n in ("beam_tilt", "L", "Dp", "Dy", "Jy"))
