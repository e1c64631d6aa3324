"""Standard output that cannot be written (``> /dev/full``, a full disk) is said as such:
"cannot write to stdout: No space left on device", exit status 2, no traceback (before,
``presets --show paper > /dev/full`` said only "No space left on device", which reads as
the input's problem, and ``--help > /dev/full`` ended in a traceback)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")


def _to_full(args: list[str]) -> subprocess.CompletedProcess:
    exe = shutil.which("heli2dof") or str(Path(sys.executable).with_name("heli2dof"))
    with open("/dev/full", "w") as full:
        return subprocess.run([exe, *args], stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=120)


@pytest.mark.parametrize("args, prog", [(["presets", "--show", "paper"], "heli2dof presets"),
                                        (["presets"], "heli2dof presets"),
                                        (["presets", "--help"], "heli2dof presets"),
                                        (["--help"], "heli2dof"), (["--version"], "heli2dof")])
def test_a_full_stdout_is_named(args, prog):
    run = _to_full(args)
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert run.returncode == 2, run.stderr
    assert lines == [f"{prog}: error: cannot write to stdout: No space left on device"], lines


def test_a_reader_that_left_is_still_quiet():
    exe = shutil.which("heli2dof") or str(Path(sys.executable).with_name("heli2dof"))
    proc = subprocess.Popen([exe, "presets", "--show", "paper"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()                 # the reader leaves before reading (| head -0)
    err = proc.stderr.read()
    assert proc.wait(timeout=120) in (0, 141) and err == "", err
