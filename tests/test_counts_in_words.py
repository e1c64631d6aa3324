"""Counts agree with their nouns wherever the commands print them: "1 step", "2 steps"."""

from __future__ import annotations

import pytest

from twin.cli.main import main
from twin.text import counted


def test_counted_takes_the_singular_for_one_only() -> None:
    assert counted(1, "step") == "1 step"
    assert counted(0, "step") == "0 steps"
    assert counted(2, "sample") == "2 samples"
    assert counted(1, "breach", "breaches") == "1 breach"
    assert counted(3, "breach", "breaches") == "3 breaches"
    assert counted(4096, "step", fmt="{:,}") == "4,096 steps"
    assert counted(1, "physics step") == "1 physics step"


@pytest.fixture(scope="module")
def one_step(tmp_path_factory):
    """A run of a single control step, recorded."""
    rrd = tmp_path_factory.mktemp("one") / "one.rrd"
    assert main(["simulate", "--duration", "0.001", "--params", "quanser-heli",
                 "--controller", "pid", "--rrd", str(rrd), "--quiet"]) == 0
    return rrd


def test_a_run_of_one_step_says_1_step(one_step, tmp_path, capsys) -> None:
    capsys.readouterr()
    assert main(["simulate", "--duration", "0.001", "--params", "quanser-heli",
                 "--controller", "pid", "--no-rrd"]) == 0
    out = capsys.readouterr().out
    assert "(1 step)" in out and "1 steps" not in out
    assert main(["replay", str(one_step), "--export", str(tmp_path / "one.csv"),
                 "--resim", "--resim-out", str(tmp_path / "one.resim.rrd"),
                 "--controller", "pid"]) == 0
    out = capsys.readouterr().out
    assert f"recording {one_step}: 1 step," in out
    assert " x 1 step to " in out
    assert "state, 1 step\n" in out
    assert "over the recorded states: 1 step," in out
    assert "1 steps" not in out


def test_outcomes_of_one_say_one() -> None:
    from twin.run.metrics import run_outcome

    out = run_outcome(stopped_early=False, stop_reason="completed", breached_stop=False,
                      breaches=0, samples_missed=1, watchdog_steps=1, sensor_fault_steps=1)
    assert out == ("degraded (1 sample missed); watchdog latched for 1 step; "
                   "sensor fault (1 step)")
