"""Helpers shared by several test modules (not a test module itself)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent


def wait_until(pred: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Poll ``pred`` every 5 ms until it is true or ``timeout`` (s) passes: a generous
    deadline (the machines are shared and loaded); a true condition returns at once."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def load_tool(name: str) -> ModuleType:
    """Import ``tools/<name>.py`` (a script, not a package module)."""
    spec = importlib.util.spec_from_file_location(f"tools_{name}", ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[f"tools_{name}"] = mod      # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


def gear_positions(tw, u):
    """``tw``'s gear-slack follower positions (tau before saturation, V) over the (T, 2)
    voltage sequence ``u``, from a reset."""
    import numpy as np

    tw.reset()
    out = np.empty_like(u)
    for k, uk in enumerate(u):
        tw.step(uk)
        out[k] = tw.gear_position
    return out


def step_batch_and_twins(batch, twins, u) -> None:
    """Step ``batch`` and the single ``twins`` (one per rig) through the commands ``u``
    (steps, rigs, 2), then hold that every rig's state, encoder report and rotor speeds
    are the single twin's bit for bit."""
    import numpy as np

    for k in range(len(u)):
        batch.step(u[k])
        for i, tw in enumerate(twins):
            tw.step(u[k, i])
    for i, tw in enumerate(twins):
        assert np.array_equal(batch.state[i], tw.state)
        assert np.array_equal(batch.measured[i], tw.measured)
        assert np.array_equal(batch.rotor_speed[i], tw.rotor_speed)


def under_a_file_size_limit(args: list[str], limit: int, cwd: Path):
    """``heli2dof ARGS`` in its own process, whose files may not grow past ``limit`` bytes
    (RLIMIT_FSIZE: a write beyond it fails as on a full disk; CPython ignores SIGXFSZ)."""
    import resource
    import shutil
    import subprocess

    exe = shutil.which("heli2dof") or str(Path(sys.executable).with_name("heli2dof"))
    return subprocess.run(
        [exe, *args], cwd=cwd, capture_output=True, text=True, timeout=300,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))


def cli_error(args: list[str], capsys) -> str:
    """The one error line of ``heli2dof ARGS`` run in-process (``capsys``: pytest's fixture):
    status 2, no traceback, nothing on stdout before it; returns the line."""
    from twin.cli.main import main

    capsys.readouterr()
    try:
        code = main(args)
    except SystemExit as exc:   # argparse's own exit
        code = exc.code
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (code, out, err)
    assert "Traceback" not in err and out == "", (out, err)
    assert len(lines) == 1 and lines[0].startswith(f"heli2dof {args[0]}: error: "), err
    return lines[0]


@contextmanager
def minimal_rig_process(script: Path | str, *args: str) -> Iterator[str]:
    """A minimal rig script (``docs/examples/minimal_rig.py`` or one built on it) in its own
    process, listening on a free loopback port; yields the host's ``udpout:`` URI."""
    proc = subprocess.Popen([sys.executable, str(script), *args, "--listen", "127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("minimal rig on "), proc.stderr.read()
        yield "udpout:" + line.split()[-1]
    finally:
        proc.terminate()
        proc.communicate(timeout=60)
