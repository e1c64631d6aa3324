"""tools/reproduce_paper.py and tools/bench.py run as examples (short), so they cannot rot."""

from __future__ import annotations

from pathlib import Path

import pytest
from _support import load_tool

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.figures
def test_reproduce_paper_short_run_writes_figures_and_table(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    mod = load_tool("reproduce_paper")
    assert mod.main(["--duration", "0.5", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "results.md").read_text()
    for label in ("ANNIBOCC", "SMC", "LQR+I", "PID", "quanser-heli", "±20 %", "normalised"):
        assert label in md
    figs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    for tag in ("paper", "quanser_heli"):
        for stem in ("fig3_tracking_annibocc", "fig4_inputs_annibocc", "fig5_tracking_smc",
                     "fig6_errors", "fig7_tau"):
            assert f"{stem}_{tag}.png" in figs


def test_reproduce_paper_table_only(tmp_path: Path) -> None:
    mod = load_tool("reproduce_paper")
    assert mod.main(["--duration", "0.2", "--out", str(tmp_path), "--no-figures"]) == 0
    assert "| paper | ANNIBOCC | nominal |" in (tmp_path / "results.md").read_text()


@pytest.mark.slow
def test_bench_quick_run(tmp_path: Path) -> None:
    mod = load_tool("bench")
    out = tmp_path / "bench.md"
    assert mod.main(["--quick", "--repeats", "1", "--out", str(out)]) == 0
    text = out.read_text()
    assert "bare `mj_step`" in text and "rollout" in text and "| 1024 |" in text
