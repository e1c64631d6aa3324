"""Instructions per call of the parts of a single-rig control step, counted by callgrind.

On the shared 2-core machine the CPU-time ratios of ``tools/bench.py`` repeat within a few
percent in one load, but move by about 10 % between a quiet machine and a loaded one (a busy
sibling hyperthread slows interpreted Python more than MuJoCo's C). An instruction count does
not move with the load at all: use it to judge a change to a step path (before and after, on
the same part), and the bench for the figures.

Each part runs ``N`` times inside ``itertools.starmap`` in a fresh interpreter under
``valgrind --tool=callgrind --collect-atstart=no --toggle-collect=starmap_next``: only the
calls are counted, not the imports or the set-up. The count per call includes starmap's own
few dozen instructions (the ``noop`` part).

Parts: ``noop``; ``bare`` (``mj_step`` of the paper model at rest); ``bare_ctrl`` (the same
with the gear servos driven, as the twin drives them); ``twin`` (``Twin.step``); ``sim``
(``SimRig`` read + write); ``safe`` (``open_rig("sim:")`` read + write: SafeRig over SimRig);
``reference`` (the paper sinusoid's sample); ``runlog`` (``RunLog.put_step`` of a
``open_rig("sim:")`` sample); ``law`` (ANNIBOCC's ``compute``: numba compiles under
valgrind first, several minutes); ``loop`` and ``safe_loop`` (a step of
:func:`~twin.run.loop.run_closed_loop` on ``SimRig`` and on ``open_rig("sim:")``, the paper
reference, with a stand-in law that returns one ANNIBOCC output every step: the closed
loop's step less the law's own work, ``law``; per step of runs of 400 steps);
``annibocc_loop`` and ``annibocc_safe_loop`` (the same runs with the ANNIBOCC law itself,
numba backend, on the Python loop: ``run_closed_loop(..., compiled=False)``) and
``compiled_loop`` and ``compiled_safe_loop`` (the same on the compiled path,
:mod:`twin.run.compiled`, the default). The parts of numba's law are left out by default.

Usage::

    python tools/step_instructions.py                 # every part but law, about 1 min each
    python tools/step_instructions.py twin sim safe   # some
    PYTHONPATH=/other/tree python tools/step_instructions.py safe   # another tree's code
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable

PARTS = ("noop", "bare", "bare_ctrl", "twin", "twin_physical", "sim", "safe", "reference",
         "runlog", "law", "loop", "safe_loop", "annibocc_loop", "annibocc_safe_loop",
         "compiled_loop", "compiled_safe_loop")
#: The parts that count a closed loop's run per step.
LOOP_PARTS = ("loop", "safe_loop", "annibocc_loop", "annibocc_safe_loop", "compiled_loop",
              "compiled_safe_loop")
#: The parts that run numba's compiled law (compiled, or loaded from its cache, under
#: valgrind first: minutes where the cache does not fit the CPU valgrind reports).
NUMBA_PARTS = ("law", "annibocc_loop", "annibocc_safe_loop", "compiled_loop",
               "compiled_safe_loop")
#: Steps of each run of the ``loop`` parts (a count is per step).
LOOP_STEPS = 400
DEFAULT = tuple(p for p in PARTS if p not in NUMBA_PARTS)


def _part(name: str) -> Callable[[], object]:
    """The call counted for part ``name`` (set up here, outside the counted region)."""
    import mujoco
    import numpy as np

    from twin.plant.params import PRESETS

    plant = PRESETS["paper"]
    u = np.array([1.0, 0.5])
    if name == "noop":
        return lambda: None
    if name == "twin_physical":
        from twin.plant.twin import Twin

        tw = Twin(PRESETS["quanser-aero"])
        return lambda: tw.step(u)
    if name in ("bare", "bare_ctrl", "twin"):
        from twin.plant.twin import Twin

        tw = Twin(plant)
        if name == "twin":
            return lambda: tw.step(u)
        m, d, step = tw.model, tw.data, mujoco.mj_step
        if name == "bare":
            mujoco.mj_resetData(m, d)
        else:
            tw.step(u)   # ctrl as the twin leaves it: servos at u, motors at tau
        return lambda: step(m, d)
    if name in ("sim", "safe"):
        from twin.hal import open_rig
        from twin.hal.sim import SimRig

        rig = SimRig(plant) if name == "sim" else open_rig("sim:", params=plant)
        rig.open()
        rig.arm()
        read, write = rig.read, rig.write

        def rw() -> None:
            read()
            write(u)
        return rw
    from controllers import make_controller, make_reference

    ref = make_reference("paper")
    if name == "reference":
        return lambda: ref(0.25)
    r0 = ref(0.0)
    # the numpy backend's output is the kernel's (same diagnostics), without numba's
    # compilation under valgrind; the law part counts the kernel itself
    backend = "auto" if name in NUMBA_PARTS else "numpy"
    ctl = make_controller("annibocc", plant.model(), plant.control_period, backend=backend)
    state = np.zeros(4)
    out = ctl.compute(0.0, state, r0)
    if name == "law":
        return lambda: ctl.compute(0.001, state, r0)
    if name in ("loop", "safe_loop"):
        return _loop(plant, ref, out, name == "safe_loop")
    if name in NUMBA_PARTS:
        return _law_loop(plant, ref, ctl, "safe" in name, name.startswith("compiled"))
    if name == "runlog":
        from twin.hal import open_rig
        from twin.run.runlog import RunLog

        rig = open_rig("sim:", params=plant)
        rig.open()
        rig.arm()
        sample = rig.read()
        runlog = RunLog(1 << 16)
        k = itertools.count()
        return lambda: runlog.put_step(next(k) & 0xFFFF, 0.0, sample, r0, out, out.u_d,
                                       0.0, 0.0)
    raise ValueError(f"unknown part {name!r}; choose from {', '.join(PARTS)}")


def _loop(plant: object, ref: object, out: object, safe: bool) -> Callable[[], object]:
    """A closed-loop run of LOOP_STEPS steps with a stand-in law (the ``loop`` parts)."""
    from controllers.base import ControlOutput
    from twin.hal import open_rig
    from twin.hal.sim import SimRig
    from twin.run.loop import run_closed_loop

    class StandIn:
        """ANNIBOCC's output every step, as the law returns it (a new ControlOutput)."""

        name = "stand-in"

        def reset(self) -> None:
            """Nothing to reset."""

        def compute(self, t: float, x: object, r: object) -> ControlOutput:
            return ControlOutput(out.u_d, out.diagnostics)  # type: ignore[attr-defined]

    rig = open_rig("sim:", params=plant) if safe else SimRig(plant)  # type: ignore[arg-type]
    law, duration = StandIn(), LOOP_STEPS * plant.control_period  # type: ignore[attr-defined]
    return lambda: run_closed_loop(law, rig, ref, duration)  # type: ignore[arg-type]


def _law_loop(plant: object, ref: object, law: object, safe: bool,
              compiled: bool) -> Callable[[], object]:
    """A closed-loop run of LOOP_STEPS steps of ANNIBOCC (the ``annibocc``/``compiled``
    loop parts)."""
    from twin.hal import open_rig
    from twin.hal.sim import SimRig
    from twin.run.loop import run_closed_loop

    rig = open_rig("sim:", params=plant) if safe else SimRig(plant)  # type: ignore[arg-type]
    duration = LOOP_STEPS * plant.control_period  # type: ignore[attr-defined]
    return lambda: run_closed_loop(law, rig, ref, duration,  # type: ignore[arg-type]
                                   compiled=compiled)


def _child(name: str, n: int) -> None:
    fn = _part(name)
    fn()   # first call outside the count (lazy imports, caches)
    for _ in itertools.starmap(fn, itertools.repeat((), n)):
        pass


def count(name: str, n: int) -> float:
    """Instructions per call of part ``name`` (callgrind, ``n`` calls; per step of the loop
    parts, ``n`` runs)."""
    cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no",
           "--toggle-collect=starmap_next", "--callgrind-out-file=/dev/null",
           sys.executable, os.path.abspath(__file__), "--child", name, str(n)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    found = re.search(r"Collected\s*:\s*(\d+)", out.stderr)
    if out.returncode != 0 or found is None:
        raise RuntimeError(f"{name}: callgrind failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return int(found.group(1)) / n / (LOOP_STEPS if name in LOOP_PARTS else 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("parts", nargs="*", default=list(DEFAULT), metavar="PART",
                   help=f"parts to count (default all but the numba ones): {', '.join(PARTS)}")
    p.add_argument("-n", type=int, default=2000, help="calls per part (default 2000)")
    p.add_argument("--child", nargs=2, metavar=("PART", "N"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        _child(args.child[0], int(args.child[1]))
        return 0
    unknown = [x for x in args.parts if x not in PARTS]
    if unknown:
        p.error(f"unknown part(s) {', '.join(unknown)}; choose from {', '.join(PARTS)}")
    if shutil.which("valgrind") is None:
        print("step_instructions: needs valgrind (apt-get install valgrind)", file=sys.stderr)
        return 2
    print(f"| part | instructions per call (n = {args.n}) |\n|---|---:|")
    for name in args.parts:
        n = max(1, args.n // LOOP_STEPS) if name in ("loop", "safe_loop") else args.n
        print(f"| {name} | {count(name, n):,.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
