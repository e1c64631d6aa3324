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


def measure(controller: str, rounds: int, duration: float) -> dict[str, object]:
    """Per round: the loop's wall time per step, its ``mj_step`` calls' mean, and the hot
    ``mj_step`` (the mean of a sample before and one after the run), all in µs."""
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
    twin_module.mj_step = timed
    try:
        run_closed_loop(law, rig, reference, duration)   # warm: numba, caches, allocator
        for _ in range(rounds):
            before = hot()
            spent[:] = [0, 0]
            t0 = clock()
            result = run_closed_loop(law, rig, reference, duration)
            wall = (clock() - t0) / result.log.n / 1e3
            in_loop = spent[0] / spent[1] / 1e3
            hot_us = 0.5 * (before + hot())
            rows.append({"loop_us": wall, "mj_step_in_loop_us": in_loop, "mj_step_hot_us": hot_us,
                         "in_loop_over_hot": in_loop / hot_us, "loop_over_hot": wall / hot_us})
    finally:
        twin_module.mj_step = real
    return {"controller": controller, "rounds": rows,
            "median": {k: statistics.median(r[k] for r in rows) for k in rows[0]},
            "load_average": os.getloadavg(), "python": platform.python_version(),
            "mujoco": mujoco.__version__, "cpus": os.cpu_count()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="annibocc")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--duration", type=float, default=1.0, help="s of each run (1 kHz)")
    args = ap.parse_args(argv)
    if args.rounds < 1 or not args.duration > 0:
        ap.error("--rounds must be >= 1 and --duration > 0")
    out = measure(args.controller, args.rounds, args.duration)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
