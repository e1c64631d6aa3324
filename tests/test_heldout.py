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


@pytest.mark.skipif(not HAVE_DATA, reason="../shared/data/aero is absent")
def test_the_published_file_predicts_the_closed_loop_log_it_never_saw(tmp_path, monkeypatch):
    """The closed-loop PD log (both axes free, both rotors driven both ways) is in no fit of
    the published file; validate reads it as it lies (.csv.gz). Measured 97.9 / 94.7 %."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    out = tmp_path / "v.json"
    assert heli2dof(["validate", str(DATA / heldout.CL_FILE), "--params", str(PUBLISHED),
                     "--controller", "aero_pd_plugin:AeroPD", "--no-backlash",
                     "--columns", heldout.CL_COLUMNS, "--summary", str(out)]) == 0
    axes = json.loads(out.read_text())["axes"]
    assert axes["pitch"]["angle_fit_pct"] > 96.0
    assert axes["yaw"]["angle_fit_pct"] > 93.0
    sys.modules.pop("aero_pd_plugin", None)
