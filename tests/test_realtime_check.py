"""tools/realtime_check.py: the rates table of the docs comes from this command; its figures
are the machine's, so this checks what it measures and reports, not the verdict."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _support import ROOT

from twin.plant.params import load_params

pytest.importorskip("pymavlink")


def _tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("realtime_check",
                                                  ROOT / "tools" / "realtime_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_rate_keeps_the_physics_timestep() -> None:
    tool = _tool()
    heli = load_params("quanser-heli")          # 1 kHz, 1 substep
    for rate, substeps in ((1000.0, 1), (500.0, 2), (250.0, 4)):
        p = tool.plant_at(heli, rate)
        assert p.control_rate_hz == rate and p.physics_substeps == substeps
        assert p.timestep == pytest.approx(heli.timestep)


def test_jitter_is_the_period_error() -> None:
    tool = _tool()
    j = tool.jitter_figures(np.array([1e-3, 1.5e-3, 0.5e-3, np.nan, 1e-3]), 1e-3)
    assert j["jitter_max_s"] == pytest.approx(0.5e-3) and j["jitter_p50_s"] == pytest.approx(
        0.25e-3)
    assert j["mean_period_s"] == pytest.approx(1e-3)


@pytest.mark.network
def test_the_command_reports_host_rig_and_link_per_rate(tmp_path, capsys) -> None:
    tool = _tool()
    out = tmp_path / "rt.json"
    assert tool.main(["--rates", "250", "--duration", "0.5", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["versions"]["mujoco"] and len(report["load_average_before"]) == 3
    (r,) = report["rates"]
    assert r["rate_hz"] == 250 and r["steps"] > 125          # the take-off comes first
    assert r["host"]["jitter_p50_s"] <= r["host"]["jitter_max_s"]
    assert {"jitter_p50_s", "jitter_p99_s", "jitter_max_s", "overruns"} <= set(r["rig"])
    assert r["round_trip_ms"]["rtt_p50_ms"] > 0
    assert r["holds"] == (r["samples_missed"] <= r["max_missed"]
                          and r["stop_reason"] == "completed")
    assert "| 250 Hz |" in capsys.readouterr().err
