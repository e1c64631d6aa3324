"""Logging overhead of the rerun recorder on the paper's closed loop.

Runs the ``heli2dof simulate`` default scenario (ANNIBOCC, ``paper`` preset, backlash,
1 kHz) alternately without and with a :class:`~twin.recording.recorder.Recorder` writing an
``.rrd`` file, in one process (interleaved, so that a slow phase of a shared machine hits
both alike), and reports the median wall-time ratio, the ratio of every round and the
spread. Wall time is that of :func:`~twin.run.loop.run_closed_loop` including the recorder's
creation, final flush and close. It also reports the process CPU time per run (the
recorder's Python work and rerun's encoder threads) and the load average before and after,
since on a shared 2-core machine another process on the second core turns the recorder's
off-thread work into wall time.

``--phases`` instead records one finished run log (the same scenario) ``--repeats`` times
in this process, with no control loop beside it, and prints the process and calling-thread
CPU time (the minimum over the repeats) of each phase of the recorder: opening the file
(``recorder_for_cli``), :meth:`~twin.recording.recorder.Recorder.start` (metadata, the 3D
rig's model and shapes), the rows (four sends and a flush: rerun's encoder and file writer
included) and :meth:`~twin.recording.recorder.Recorder.finish` (the last rows, the outcome,
the final blueprint, the close). The process figure less the calling thread's is rerun's
threads (and the recorder's own sender thread, which sends what is final every flush
interval); the sum is the recorder's own work, the on/off difference less it what running
beside the control loop adds.

Usage::

    python tools/bench_logging.py [--duration 25] [--repeats 5] [--json out.json] [--phases]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers import make_controller, make_reference
from twin.hal import open_rig
from twin.plant.params import load_params
from twin.recording.recorder import recorder_for_cli
from twin.run.loop import run_closed_loop
from twin.run.scenario import PAPER_DURATION_S, run_metadata


def _paper_run(duration: float, seed: int) -> tuple[Any, Any, Any, Any, dict]:
    """``(plant, controller, reference, rig, meta)`` of the paper scenario on ``sim:``."""
    plant = load_params("paper")
    controller = make_controller("annibocc", plant.model(), plant.control_period,
                                 rng=np.random.default_rng(seed))
    reference = make_reference("paper")
    rig = open_rig("sim:", params=plant, backlash=True)
    meta = run_metadata(controller=controller, plant=plant, nominal=plant, reference=reference,
                        duration=duration, rig_uri="sim:", backlash=True, seed=seed)
    return plant, controller, reference, rig, meta


def one_run(duration: float, rrd: Path | None, seed: int = 0) -> tuple[float, float]:
    """Wall and process CPU time (s) of one paper closed loop, recording to ``rrd`` when
    given."""
    plant, controller, reference, rig, meta = _paper_run(duration, seed)
    c0 = time.process_time()
    t0 = time.perf_counter()
    sink = None if rrd is None else recorder_for_cli(rrd_path=rrd, model_params=plant)
    result = run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    if result.stopped_early:
        raise SystemExit(f"benchmark run stopped early: {result.stop_reason}")
    return wall, cpu


class _Capture:
    """A run-loop sink that keeps the run's log, metadata and result (no recording)."""

    def start(self, meta: dict, runlog: object) -> None:
        self.meta, self.runlog = meta, runlog

    def update(self, k: int) -> None:
        pass

    def finish(self, result: object) -> None:
        self.result = result


def _captured(duration: float, seed: int = 0) -> tuple[object, _Capture]:
    """The paper scenario run once, its log kept for :func:`record_phases`."""
    plant, controller, reference, rig, meta = _paper_run(duration, seed)
    cap = _Capture()
    run_closed_loop(controller, rig, reference, duration, sink=cap, meta=meta)
    return plant, cap


def record_phases(plant: object, cap: _Capture, rrd: Path, sends: int = 4
                  ) -> dict[str, tuple[float, float]]:
    """Phase -> (process CPU, calling-thread CPU), s, of recording the finished run log of
    ``cap`` to ``rrd``: ``open``, ``start``, ``rows`` (``sends`` sends of what is final, then
    a flush, so that rerun's threads have encoded and written them) and ``finish``."""
    out = {}
    n = cap.runlog.n

    def timed(name: str, fn: object) -> object:
        p, t = time.process_time(), time.thread_time()
        value = fn()
        out[name] = (time.process_time() - p, time.thread_time() - t)
        return value

    rec = timed("open", lambda: recorder_for_cli(rrd_path=rrd, model_params=plant))
    timed("start", lambda: (rec.start(cap.meta, cap.runlog), rec.rec.flush()))

    def rows() -> None:
        for j in range(1, sends + 1):
            rec.update(n * j // sends - (1 if j == sends else 0))  # the last row: finish's
            rec.send_pending()
        rec.rec.flush()

    timed("rows", rows)
    timed("finish", lambda: rec.finish(cap.result))
    return out


def phases_main(duration: float, repeats: int) -> int:
    """``--phases``: the recorder's own CPU time per phase (see the module docstring)."""
    load_before = os.getloadavg()
    plant, cap = _captured(duration)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        record_phases(plant, cap, Path(tmp) / "warmup.rrd")
        for i in range(repeats):
            rrd = Path(tmp) / f"phases{i}.rrd"
            runs.append(record_phases(plant, cap, rrd))
            size = rrd.stat().st_size
            rrd.unlink()
    print(f"recording a finished {duration:g} s run log, {repeats} repeats (min), "
          f"rrd {size / 1e6:.1f} MB")
    for name in (*runs[0], "total"):
        both = [sum(r.values(), start=np.zeros(2)) if name == "total" else np.array(r[name])
                for r in runs]
        proc, thread = min(b[0] for b in both), min(b[1] for b in both)
        print(f"  {name:7s} process {1e3 * proc:7.1f} ms   calling thread {1e3 * thread:7.1f} ms")
    print(f"  load avg {' '.join(f'{v:.2f}' for v in load_before)} before, "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())} after ({os.cpu_count()} CPUs)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print (and optionally write) the overhead figures."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=PAPER_DURATION_S, metavar="S")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", type=Path, default=None, metavar="PATH")
    p.add_argument("--phases", action="store_true",
                   help="the recorder's own CPU time per phase, no control loop beside it")
    args = p.parse_args(argv)
    if args.phases:
        return phases_main(args.duration, args.repeats)
    off, on, cpu_off, cpu_on = [], [], [], []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        one_run(0.2, None)  # warm-up: imports, model compilation caches
        one_run(0.2, Path(tmp) / "warmup.rrd")
        for i in range(args.repeats):
            wall, cpu = one_run(args.duration, None)
            off.append(wall)
            cpu_off.append(cpu)
            rrd = Path(tmp) / f"bench{i}.rrd"
            wall, cpu = one_run(args.duration, rrd)
            on.append(wall)
            cpu_on.append(cpu)
            size = rrd.stat().st_size
    load_after = os.getloadavg()
    ratio = float(np.median(on) / np.median(off))
    rounds = [a / b for a, b in zip(on, off, strict=True)]
    from controllers import _annibocc_kernel

    out = {"annibocc_backend": "numba" if _annibocc_kernel.AVAILABLE else "numpy",
           "round_ratios": rounds, "duration_s": args.duration,
           "steps": int(round(args.duration * 1000)),
           "repeats": args.repeats, "wall_off_s": off, "wall_on_s": on,
           "median_off_s": float(np.median(off)), "median_on_s": float(np.median(on)),
           "overhead_ratio": ratio, "overhead_percent": 100.0 * (ratio - 1.0),
           "cpu_off_s": cpu_off, "cpu_on_s": cpu_on,
           "median_cpu_off_s": float(np.median(cpu_off)),
           "median_cpu_on_s": float(np.median(cpu_on)),
           "loadavg_before": list(load_before), "loadavg_after": list(load_after),
           "cpu_count": os.cpu_count(), "rrd_bytes": size}
    print(f"closed loop {args.duration:g} s at 1 kHz, {args.repeats} interleaved repeats, "
          f"ANNIBOCC backend {out['annibocc_backend']}")
    print(f"  logging off: median {out['median_off_s']:.3f} s  {[round(v, 3) for v in off]}")
    print(f"  logging on : median {out['median_on_s']:.3f} s  {[round(v, 3) for v in on]}")
    print(f"  overhead   : {out['overhead_percent']:+.1f} %  (ratio {ratio:.3f}); "
          f"rrd {size / 1e6:.1f} MB")
    print(f"  per round  : {', '.join(f'{100 * (r - 1):+.1f} %' for r in rounds)}")
    extra = out["median_cpu_on_s"] - out["median_cpu_off_s"]
    print(f"  process CPU: off {out['median_cpu_off_s']:.3f} s, on {out['median_cpu_on_s']:.3f} s "
          f"(medians; recorder + rerun threads {extra:+.3f} s)")
    print(f"  load avg   : {' '.join(f'{v:.2f}' for v in load_before)} before, "
          f"{' '.join(f'{v:.2f}' for v in load_after)} after ({os.cpu_count()} CPUs)")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
