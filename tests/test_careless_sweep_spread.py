"""``sweep`` / ``tune --initial-spread`` past the pitch stops, and runs that stop early.

Before: ``heli2dof sweep --controller pid --initial-spread 10 -n 8`` exited 0 with 7 of
the 8 rigs stopped at step 0 (drawn past the stops, outside the safety envelope), the
summary saying only "stopped early: 7" over a table of zeros; nothing said why.
"""

from __future__ import annotations

import sys
import textwrap

import pytest

from twin.cli.main import main

LAW = textwrap.dedent('''
    import numpy as np
    from controllers.base import ControlOutput, check_dt


    class LateRaise:
        name = "late-raise"

        def __init__(self, model, dt, **gains):
            self.model, self.dt = model, check_dt(dt)

        def reset(self):
            pass

        def describe(self):
            return {"name": self.name}

        def compute(self, t, x, ref):
            if t >= 0.2:
                raise RuntimeError("late boom")
            return ControlOutput(np.zeros(2), {})
''')


@pytest.mark.parametrize("command", [["sweep", "--no-plots"], ["tune", "--trials", "1"]])
def test_a_spread_past_the_stops_is_refused_before_any_run(command, tmp_path, capsys):
    out = tmp_path / "out"
    code = main([*command, "--controller", "pid", "--initial-spread", "10", "-n", "4",
                 "--duration", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert (f"heli2dof {command[0]}: error: --initial-spread 10 rad draws initial pitches "
            "up to ±10 rad, past the pitch stops of paper ([-0.7069, 0.7069] rad)") in err
    assert "at most 0.7069 rad (40.5 deg)" in err
    assert not out.exists()


def test_a_spread_within_the_stops_is_accepted():
    import argparse

    from twin.cli.sweep import check_initial_spread, spec_from_args

    args = argparse.Namespace(
        controller="pid", params="quanser-aero", perturb=0.2, backlash_spread=0.0,
        initial_spread=1.1, noise=0.0, n=2, duration=1.0, seed=0, reference="paper",
        gain_set=None, gains=None, gain=[], batch_size=8)
    check_initial_spread(spec_from_args(args))          # the AERO's stops are ±1.1 rad
    args.initial_spread = 1.1000001
    with pytest.raises(ValueError, match="past the pitch stops of quanser-aero"):
        check_initial_spread(spec_from_args(args))


def test_runs_that_stop_early_are_told_by_reason(tmp_path, capsys):
    (tmp_path / "laterlaw.py").write_text(LAW)
    sys.path.insert(0, str(tmp_path))
    try:
        code = main(["sweep", "--controller", "laterlaw:LateRaise", "-n", "2", "--duration",
                     "0.5", "--out", str(tmp_path / "sw"), "--no-plots", "--record-worst",
                     "0", "--quiet"])
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("laterlaw", None)
    err = capsys.readouterr().err
    assert code == 0, err
    assert ("heli2dof sweep: 2 of 2 runs stopped early: PluginLawError 2 (run 0 at step 200: "
            "PluginLawError: laterlaw:LateRaise: compute() raised RuntimeError: late boom "
            "at t=0.2 s)") in err
