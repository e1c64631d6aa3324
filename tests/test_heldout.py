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


def test_a_floor_term_the_residual_asks_for_is_held_only_in_place_of_a_damping():
    """The hold of a collinear group (``_held_of``), on groups the logs' tie rounds met
    (shares of the null direction and the cost's gradient as calibrate printed them;
    docs/calibration.md section 9). Unit F's free swing from ``quanser-aero``: Dp leads the
    group, and the air drag at 0 drops out first (4a960b1: 93 % instead of 77 %); so on the
    judged kind's log, where the residual asks for a little pitch air drag (gradient < 0).
    Unit D's 8 V step from ``quanser-aero2``: the motor's scale leads, and the beam's air
    drag at 0, asked for, stays in the fit: the motor's gain is held (66.2 % instead of
    53.7 % on its first half). With that gradient's sign turned, the drag is held."""
    from twin.calibration.fit import _held_of
    from twin.plant.params import load_params

    aero, aero2 = load_params("quanser-aero"), load_params("quanser-aero2")
    swing = {"Dp": 0.463, "coulomb_pitch": 0.462, "Dy": 5.64, "beam_drag_pitch": 2.21,
             "beam_drag_yaw": 25.7}
    assert _held_of(list(swing), ["Dp"], [], swing, aero) == "beam_drag_pitch"
    judged = {"Dp": 8.04e-5, "coulomb_pitch": 0.0135, "thrust_pitch": -0.00568,
              "beam_drag_pitch": -0.00187}
    assert _held_of(list(judged), ["Dp"], [], judged, aero) == "beam_drag_pitch"
    step = {"Dp": 0.0138, "L": -0.13, "h": -1.94, "coulomb_pitch": 0.632,
            "motor_gain_pitch": 0.0674, "rotor_inertia_pitch": -0.0671, "thrust_pitch": 0.348,
            "drag_pitch": -0.104, "beam_drag_pitch": -0.0438}
    top = ["motor_gain_pitch", "drag_pitch"]
    assert _held_of(list(step), top, [], step, aero2) == "motor_gain_pitch"
    turned = {**step, "beam_drag_pitch": 0.0438}
    assert _held_of(list(step), top, [], turned, aero2) == "beam_drag_pitch"
    # a reference among the members is held whatever the floor terms' gradients; an ideal
    # base keeps the order
    assert _held_of(["beam_iyy", *step], top, ["beam_iyy"], {"beam_iyy": 0.0, **turned},
                    aero2) == "beam_iyy"
    assert _held_of(list(swing), ["Dp"], [], swing, load_params("quanser-heli")) == "Dp"
