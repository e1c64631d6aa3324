"""``heli2dof check-rig sim:PRESET --yes`` passes on every preset of the twin.

A lab's first command on the twin: before the fix ``sim:paper`` failed its own pitch check.
Its default pitch pulse was capped at 18 V (3/4 of an assumed 24 V amplifier: the paper
preset has no voltage limit), and the paper's beam needs 64.9 V to leave its stop (Kpp =
0.0011 N m/V against m g L cos(-40.5 deg) = 0.057 N m): the pitch moved -0.0001 rad.
"""

from __future__ import annotations

import json

import pytest
from _support import cli_error

from twin.cli.main import main
from twin.plant.params import PRESET_NAMES


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_check_rig_passes_on_each_twin_preset(tmp_path, capsys, preset):
    report = tmp_path / "report.json"
    code = main(["check-rig", f"sim:{preset}", "--yes", "--report", str(report)])
    out = capsys.readouterr().out
    assert code == 0, out
    found = json.loads(report.read_text())
    assert found["passed"] and "FAIL" not in out
    assert found["pulses"]["pitch"]["peak_pitch_rad"] > 0   # it lifted the beam


def test_a_pulse_below_the_hold_voltage_says_so(capsys):
    """A pulse the beam cannot lift with names the voltage it needs, not a wiring fault."""
    code = main(["check-rig", "sim:paper", "--yes", "--volts", "18", "6"])
    out = capsys.readouterr().out
    assert code == 1
    line = next(t for t in out.splitlines() if "[FAIL]" in t)
    assert "pitch motor moves its axis" in line
    assert "+18.0 V is below the 64.9 V that holds the beam" in line and "--volts" in line
    assert "not wired" not in line


def test_params_with_a_bare_sim_uri_is_the_twin_brought_up(capsys):
    """``check-rig sim: --params quanser-heli`` brought up paper (the twin was reopened at
    its rest pose without --params)."""
    assert main(["check-rig", "sim:", "--params", "quanser-heli", "--yes"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("check-rig sim:: preset quanser-heli, 1000 Hz")
    assert "pitch direction matches quanser-heli" in out


@pytest.mark.parametrize("uri, says", [
    ("sim:paper", "sim:paper and --params quanser-heli name two parameter sets for the twin"),
    ("quanser:heli@0", "--params quanser-heli: a quanser: rig takes its parameters from its "
                       "URI (?preset=) or its map (?map=), not --params")])
def test_params_beside_a_uri_that_names_its_set_is_refused(capsys, uri, says):
    """(It was ignored without a word: sim:paper was brought up as paper.)"""
    line = cli_error(["check-rig", uri, "--params", "quanser-heli", "--yes"], capsys)
    assert says in line, line


class _ClosedTerminal:
    """A terminal whose input has ended (Ctrl-D, or ``script ... < /dev/null``)."""

    def isatty(self) -> bool:
        return True

    def readline(self, *args: object) -> str:
        return ""


def test_end_of_input_at_a_prompt_is_a_no(monkeypatch, capsys):
    """EOF at ``continue? [y/N]`` declines the step (exit 1, as 'n' does), not an internal
    error (EOFError, exit 70)."""
    monkeypatch.setattr("sys.stdin", _ClosedTerminal())
    code = main(["check-rig", "sim:paper"])
    out = capsys.readouterr().out
    assert code == 1, out
    assert "[end of input] no" in out and "nothing checked" in out
