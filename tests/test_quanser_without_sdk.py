"""What a user sees of the ``quanser:`` backend where Quanser's HIL library is not
installed (docs/quanser.md: one error line that says what to install, exit status 2,
nothing moves): each command that opens the board, in its own process as a user runs it."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

from twin.hal.loopback import HELI2DOF

pytestmark = pytest.mark.skipif(importlib.util.find_spec("quanser") is not None,
                                reason="a quanser package is installed here")


@pytest.mark.parametrize("args", [
    ["check-rig", "quanser:aero@0", "--yes"],
    ["check-rig", "quanser:heli@q8_usb:0", "--yes"],
    ["simulate", "--rig", "quanser:aero@0", "--params", "quanser-aero", "--duration", "1",
     "--no-rrd"],
    ["rig", "--plant", "quanser:aero2@0", "--duration", "1"],
], ids=["check-rig", "check-rig-q8", "simulate", "rig-plant"])
def test_quanser_without_the_hil_library_says_what_to_install(tmp_path, args) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", HELI2DOF, *args], capture_output=True,
                       text=True, timeout=120, cwd=tmp_path, env=env)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(err) == 1, r.stderr
    line = err[0]
    assert line.startswith(f"heli2dof {args[0]}: error: "), line
    for says in ("quanser.hardware", "Quanser SDK", "quanser_sdk_linux", "pip install",
                 'python -c "from quanser.hardware import HIL"'):
        assert says in line, (says, line)
    assert "armed" not in r.stdout.lower() and "report" not in r.stdout, r.stdout
