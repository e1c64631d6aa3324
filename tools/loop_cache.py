"""What one ``mj_step`` costs inside the closed loop, against the same call in a hot loop.

``tools/bench.py`` divides a closed-loop step by a bare ``mj_step`` timed in a tight loop,
where MuJoCo's code and data stay in the core's caches. Inside the closed loop the law, the
rig, the reference and the run log run between two physics steps, and each step then finds
MuJoCo's code partly evicted. This tool times the ``mj_step`` calls of
:meth:`twin.plant.twin.Twin.step` inside :func:`twin.run.loop.run_closed_loop` (the module's
``mj_step`` wrapped by two ``time.perf_counter_ns`` reads, about 0.1 µs), and, around each
run, the same ``mj_step`` on the same data in a hot loop; per round, and their medians.

Usage::

    python tools/loop_cache.py [--controller annibocc] [--rounds 7] [--duration 1.0]
                               [--path python|compiled|both]

``--path``: the Python loop (``run_closed_loop(..., compiled=False)``, whose ``mj_step``
calls are timed), the compiled path (:mod:`twin.run.compiled`, ANNIBOCC only: its
``mj_step`` is called from compiled code, so only the loop and the hot call are timed), or
both, by turns in each round (default: both where the law has the compiled path).

The ratio ``in loop / hot`` is the part of the bench's closed-loop ratio that no Python cut
can remove: a machine with smaller caches (or busier neighbours on them) shows a larger one.
Figures are wall time (``perf_counter``): run it on an idle machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

if importlib.util.find_spec("twin") is None:  # a clone without `pip install .`: its root
    sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import twin.plant.twin as twin_module  # noqa: E402
from controllers import make_controller, make_reference  # noqa: E402
from twin.hal.sim import SimRig  # noqa: E402
from twin.plant.params import PRESETS  # noqa: E402
from twin.run.loop import run_closed_loop  # noqa: E402

HOT_STEPS = 2000


def measure(controller: str, rounds: int, duration: float,
            compiled: bool = False) -> dict[str, object]:
    """Per round: the loop's wall time per step, its ``mj_step`` calls' mean (the Python
    loop only: None on the compiled path), and the hot ``mj_step`` (the mean of a sample
    before and one after the run), all in µs."""
    plant = PRESETS["paper"]
    rig = SimRig(plant)
    law = make_controller(controller, plant.model(), plant.control_period,
                          rng=np.random.default_rng(0))
    reference = make_reference("paper")
    clock, real = time.perf_counter_ns, mujoco.mj_step
    spent = [0, 0]

    def timed(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        t0 = clock()
        real(m, d)
        spent[0] += clock() - t0
        spent[1] += 1

    def hot() -> float:
        m, d = rig.twin.model, rig.twin.data
        t0 = clock()
        for _ in range(HOT_STEPS):
            real(m, d)
        return (clock() - t0) / HOT_STEPS / 1e3

    rows = []
    if not compiled:
        twin_module.mj_step = timed
    try:
        # warm: numba, caches, allocator
        run_closed_loop(law, rig, reference, duration, compiled=compiled)
        for _ in range(rounds):
            before = hot()
            spent[:] = [0, 0]
            t0 = clock()
            result = run_closed_loop(law, rig, reference, duration, compiled=compiled)
            wall = (clock() - t0) / result.log.n / 1e3
            in_loop = None if compiled else spent[0] / spent[1] / 1e3
            hot_us = 0.5 * (before + hot())
            rows.append({"loop_us": wall, "mj_step_in_loop_us": in_loop,
                         "mj_step_hot_us": hot_us,
                         "in_loop_over_hot": None if compiled else in_loop / hot_us,
                         "loop_over_hot": wall / hot_us,
                         "compiled_steps": result.compiled_steps, "steps": result.log.n})
    finally:
        twin_module.mj_step = real
    median = {k: (None if rows[0][k] is None else statistics.median(r[k] for r in rows))
              for k in rows[0]}
    return {"controller": controller, "path": "compiled" if compiled else "python",
            "rounds": rows, "median": median, "load_average": os.getloadavg(),
            "python": platform.python_version(), "mujoco": mujoco.__version__,
            "cpus": os.cpu_count()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="annibocc")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--duration", type=float, default=1.0, help="s of each run (1 kHz)")
    ap.add_argument("--path", choices=("python", "compiled", "both"), default="both")
    args = ap.parse_args(argv)
    if args.rounds < 1 or not args.duration > 0:
        ap.error("--rounds must be >= 1 and --duration > 0")
    paths = {"python": [False], "compiled": [True], "both": [False, True]}[args.path]
    if args.controller != "annibocc":
        if args.path == "compiled":
            ap.error("the compiled path runs the annibocc law only")
        paths = [False]
    # by turns: one round of each path at a time, so that both see the same machine
    out: dict[str, list[dict[str, object]]] = {}
    for _ in range(args.rounds):
        for compiled in paths:
            res = measure(args.controller, 1, args.duration, compiled)
            out.setdefault(res["path"], []).append(res)
    paths_out = {}
    for path, runs in out.items():
        rows = [r for run in runs for r in run["rounds"]]
        paths_out[path] = {"rounds": rows, "median": {
            k: (None if rows[0][k] is None else statistics.median(r[k] for r in rows))
            for k in rows[0]}}
    report: dict[str, object] = {"paths": paths_out}
    report.update(controller=args.controller, load_average=os.getloadavg(),
                  python=platform.python_version(), mujoco=mujoco.__version__,
                  cpus=os.cpu_count())
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
