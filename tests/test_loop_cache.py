"""tools/loop_cache.py: the in-loop mj_step probe runs, counts every physics step of the run,
and leaves the twin's mj_step as it found it."""

from __future__ import annotations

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
