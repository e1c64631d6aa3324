"""tools/loop_cache.py: the in-loop mj_step probe runs, counts every physics step of the run,
and leaves the twin's mj_step as it found it."""

from __future__ import annotations

import json

import mujoco
import pytest
from _support import load_tool

import twin.plant.twin as twin_module


def test_probe_times_the_loops_mj_step_and_restores_it() -> None:
    tool = load_tool("loop_cache")
    out = tool.measure("pid", rounds=2, duration=0.05)
    assert twin_module.mj_step is mujoco.mj_step
    assert len(out["rounds"]) == 2
    for row in out["rounds"]:
        assert 0 < row["mj_step_in_loop_us"] < row["loop_us"]
        assert row["mj_step_hot_us"] > 0
        assert row["loop_over_hot"] > row["in_loop_over_hot"] > 0


def test_probe_refuses_an_empty_run() -> None:
    tool = load_tool("loop_cache")
    with pytest.raises(SystemExit):
        tool.main(["--rounds", "0"])


def test_probe_of_the_compiled_path_times_the_loop(capsys) -> None:
    tool = load_tool("loop_cache")
    out = tool.measure("annibocc", rounds=1, duration=0.3, compiled=True)
    assert twin_module.mj_step is mujoco.mj_step
    row = out["rounds"][0]
    assert out["path"] == "compiled" and row["mj_step_in_loop_us"] is None
    assert row["compiled_steps"] > 0.9 * row["steps"]
    assert row["loop_over_hot"] > 0
    assert tool.main(["--rounds", "1", "--duration", "0.05"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["paths"]) == {"python", "compiled"}
