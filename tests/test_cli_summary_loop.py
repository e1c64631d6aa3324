"""``heli2dof simulate`` says which loop ran the steps: in ``--summary`` and on screen."""

from __future__ import annotations

import json

import pytest

from twin.cli.main import main


@pytest.mark.parametrize("controller", ["annibocc", "pid"])
def test_the_summary_names_the_loop_that_ran(tmp_path, capsys, controller):
    summary = tmp_path / "s.json"
    code = main(["simulate", "--no-rrd", "--duration", "0.3", "--controller", controller,
                 "--summary", str(summary)])
    out = capsys.readouterr().out
    assert code in (0, 1), out   # PID breaches the barrier on paper (outcome breached)
    loop = json.loads(summary.read_text())["loop"]
    try:
        import numba  # noqa: F401
        compiled = controller == "annibocc"
    except ImportError:
        compiled = False
    assert loop == ("compiled" if compiled else "python")
    line = next(t for t in out.splitlines() if "wall time" in t)
    assert line.endswith(f"({loop} loop)")
