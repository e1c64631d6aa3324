"""docs/results.md publishes what a user gets: one of its rows, recomputed by the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from twin.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
#: The row checked: ANNIBOCC with the paper's gains on the rig preset, where the safety
#: layer's clamp of u_d to the voltage limits shapes the result.
ROW = ("quanser-heli", "ANNIBOCC (gain set=paper)", "nominal")
ROW_COMMAND = ["simulate", "--params", "quanser-heli", "--gain-set", "paper", "--no-rrd",
               "--quiet"]


def _published_row() -> dict[str, list[str]]:
    lines = (ROOT / "docs" / "results.md").read_text().splitlines()
    header = next(ln for ln in lines if ln.startswith("| preset |"))
    names = [c.strip() for c in header.strip("|").split("|")]
    for line in lines:
        cells = [c.strip() for c in line.strip("|").split("|")]
        if tuple(cells[:3]) == ROW:
            row = dict(zip(names, cells, strict=True))
            return {k: row[k].split(" / ") for k in ("RMS err [deg]", "max err [deg]", "TV [V]")}
    raise AssertionError(f"docs/results.md has no row {ROW}")


@pytest.mark.slow
def test_a_published_row_equals_what_heli2dof_simulate_prints(tmp_path, capsys):
    published = _published_row()
    duration = next(ln for ln in (ROOT / "docs" / "results.md").read_text().splitlines()
                    if "--duration" in ln).split("--duration ")[1].split()[0]
    summary = tmp_path / "summary.json"
    assert main([*ROW_COMMAND, "--duration", duration, "--summary", str(summary)]) == 0
    capsys.readouterr()
    s = json.loads(summary.read_text())
    deg = 180.0 / math.pi
    assert [f"{v * deg:.4f}" for v in s["rms_error_rad"]] == published["RMS err [deg]"]
    assert [f"{v * deg:.4f}" for v in s["max_abs_error_rad"]] == published["max err [deg]"]
    assert [f"{v:.0f}" for v in s["input_total_variation"]] == published["TV [V]"]
