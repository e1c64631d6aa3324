"""Speed of the twin, measured against MuJoCo itself in one run (issue 6).

Every figure is a ratio to a baseline measured in the same process, so that the table
holds on any machine:

(a) per-step cost: bare ``mj_step`` of ``models/heli2dof.xml`` (via
    ``twin.model_builder.build_model(PRESETS['paper'])``: 6 dofs, 4 actuators, the gear
    slack included), ``Twin.step``, and the closed loop (:func:`twin.loop.run_closed_loop`
    on ``SimRig``) per controller, logging off and on (rerun ``.rrd`` via ``twin.recording``);
(b) ANNIBOCC closed loop with 50, 150, 500 and 1500 RBF nodes;
(c) batched rig-steps/s for N = 1, 64, 1024 (:mod:`twin.batch` with
    :class:`controllers.BatchANNIBOCC`) against MuJoCo's batched physics (``mujoco.rollout``,
    open loop, the same model, one call of many steps).

Each timing is the best of ``--repeats`` runs (the machines are shared; the minimum is the
least disturbed). Usage::

    python tools/bench.py                  # prints the table, writes docs/benchmarks.md
    python tools/bench.py --quick --out -  # a fast smoke run, table to stdout only
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from controllers import (
    CONTROLLER_NAMES,
    BatchANNIBOCC,
    _annibocc_kernel,
    make_controller,
    make_reference,
)
from twin.batch import BatchTwin, run_batch_closed_loop
from twin.hal.sim import SimRig
from twin.loop import run_closed_loop
from twin.model_builder import build_model
from twin.params import PRESETS
from twin.twin import Twin

ROOT = Path(__file__).resolve().parent.parent
GOAL_LOOP = 5.0       # closed-loop ANNIBOCC step, logging off, <= 5x bare mj_step
GOAL_LOGGING = 1.15   # logging on <= 15 % more than off
GOAL_BATCH = 0.5      # batched closed loop >= 50 % of MuJoCo's batched physics


def best_of(fn: Callable[[], float], repeats: int) -> float:
    """Minimum over ``repeats`` calls of ``fn`` (each returns seconds per unit)."""
    return min(fn() for _ in range(repeats))


def bare_mj_step(n: int) -> float:
    """Seconds per bare ``mj_step`` of the paper model from a Python loop."""
    m = build_model(PRESETS["paper"])
    d = mujoco.MjData(m)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(n):
        step(m, d)
    return (time.perf_counter() - t0) / n


def twin_step(n: int) -> float:
    """Seconds per :meth:`Twin.step` with a constant command (paper, backlash on)."""
    tw = Twin("paper")
    u = np.array([80.0, 5.0])
    t0 = time.perf_counter()
    for _ in range(n):
        tw.step(u)
    return (time.perf_counter() - t0) / n


def closed_loop(controller: str, duration: float, *, rrd: Path | None = None,
                **gains: object) -> float:
    """Seconds per step of the paper closed loop (``run_closed_loop`` wall / steps)."""
    plant = PRESETS["paper"]
    ctl = make_controller(controller, plant.model(), plant.control_period, **gains)
    sink = None
    if rrd is not None:
        from twin.recording import recorder_for_cli

        sink = recorder_for_cli(rrd_path=rrd, model_params=plant)
    t0 = time.perf_counter()
    res = run_closed_loop(ctl, SimRig(plant), make_reference("paper"), duration, sink=sink)
    wall = time.perf_counter() - t0
    if res.stopped_early:
        raise RuntimeError(f"{controller}: benchmark run stopped early: {res.stop_reason}")
    return wall / res.steps


def rollout_physics(n_rigs: int, n_steps: int) -> float:
    """MuJoCo's batched physics: rig-steps/s of one open-loop ``rollout`` call."""
    m = build_model(PRESETS["paper"])
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    s0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s0, spec)
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    state0 = np.tile(s0, (n_rigs, 1))
    ctrl = np.zeros((n_rigs, n_steps, m.nu))
    ctrl[:, :, 0] = 80.0   # hold the beam against gravity; the servos stay at 0
    out = np.empty((n_rigs, n_steps, s0.size))
    with rollout.Rollout(nthread=nthread) as pool:
        pool.rollout([m] * n_rigs, datas, state0, ctrl, nstep=n_steps, state=out,
                     skip_checks=True)                                     # warm-up
        t0 = time.perf_counter()
        pool.rollout([m] * n_rigs, datas, state0, ctrl, nstep=n_steps, state=out,
                     skip_checks=True)
        return n_rigs * n_steps / (time.perf_counter() - t0)


def batch_closed_loop(n_rigs: int, duration: float) -> float:
    """Rig-steps/s of :func:`run_batch_closed_loop` with :class:`BatchANNIBOCC`."""
    plant = PRESETS["paper"]
    with BatchTwin(plant, n_rigs) as bt:
        ctl = BatchANNIBOCC(plant.model(), plant.control_period, n_rigs)
        run_batch_closed_loop(ctl, bt, make_reference("paper"), 0.02, record=False)
        bt.reset()
        res = run_batch_closed_loop(ctl, bt, make_reference("paper"), duration, record=False)
        return n_rigs * round(duration / plant.control_period) / res.wall_s


def machine() -> dict[str, str]:
    """Machine and versions for the table header."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    numba = "not installed"
    if _annibocc_kernel.AVAILABLE:
        numba = _annibocc_kernel.numba.__version__
    return {"cpu": f"{cpu}, {os.cpu_count()} logical CPUs",
            "os": platform.platform(), "python": platform.python_version(),
            "mujoco": mujoco.__version__, "numpy": np.__version__, "numba": numba}


def _ok(flag: bool) -> str:
    return "met" if flag else "**not met**"


def run(args: argparse.Namespace) -> str:
    """Measure everything; return the markdown report."""
    rep = args.repeats
    n_bare = 5000 if args.quick else 50000
    dur = 0.5 if args.quick else args.duration
    lines: list[str] = []
    bare = best_of(lambda: bare_mj_step(n_bare), rep)
    tw = best_of(lambda: twin_step(n_bare), rep)
    rows = [("bare `mj_step` (paper model, 6 dof, 4 actuators)", bare, ""),
            ("`Twin.step` (backlash on, 1 substep)", tw, "")]
    for name in CONTROLLER_NAMES:
        closed_loop(name, 0.05)  # warm-up (numba cache load, imports)
        rows.append((f"closed loop `{name}`, logging off", best_of(
            lambda name=name: closed_loop(name, dur), rep), name))
    loop_ann = rows[2][1]
    if "annibocc" in CONTROLLER_NAMES and _annibocc_kernel.AVAILABLE:
        rows.append(("closed loop `annibocc`, numpy backend, logging off", best_of(
            lambda: closed_loop("annibocc", dur, backend="numpy"), rep), ""))
    logging_note = ""
    log_on: float | None = None
    try:
        import twin.recording  # noqa: F401
    except ImportError as exc:
        logging_note = f"logging-on rows skipped: twin.recording unavailable ({exc})"
    else:
        with tempfile.TemporaryDirectory() as tmp:
            for name in CONTROLLER_NAMES:
                v = best_of(lambda name=name: closed_loop(
                    name, dur, rrd=Path(tmp) / f"{name}.rrd"), rep)
                rows.append((f"closed loop `{name}`, logging on (rerun .rrd)", v, name))
                if name == "annibocc":
                    log_on = v

    m = machine()
    lines += ["# Benchmarks", "",
              "Measured by `python tools/bench.py` (issue 6). Every ratio is to the bare "
              "`mj_step` measured in the same run; each timing is the best of "
              f"{rep} runs.", "",
              f"- machine: {m['cpu']}; {m['os']}",
              f"- versions: Python {m['python']}, MuJoCo {m['mujoco']}, numpy {m['numpy']}, "
              f"numba {m['numba']}",
              f"- closed-loop runs: paper preset, backlash on, paper reference, {dur:g} s at "
              "1 kHz, `run_closed_loop` + `SimRig` (wall time / steps)", "",
              "## (a) Per-step cost", "",
              "| what | µs/step | × bare mj_step |", "|---|---:|---:|"]
    for label, sec, _ in rows:
        lines.append(f"| {label} | {sec * 1e6:.1f} | {sec / bare:.2f} |")
    lines.append("")
    ratio = loop_ann / bare
    lines.append(f"- Goal: ANNIBOCC closed loop, logging off ≤ {GOAL_LOOP:g}× bare mj_step: "
                 f"{ratio:.2f}× — {_ok(ratio <= GOAL_LOOP)}.")
    if log_on is not None:
        over = log_on / loop_ann
        lines.append(f"- Goal: logging on ≤ {100 * (GOAL_LOGGING - 1):.0f} % more than off: "
                     f"{100 * (over - 1):+.1f} % — {_ok(over <= GOAL_LOGGING)}.")
    else:
        lines.append(f"- Logging goal not measured: {logging_note}.")

    lines += ["", "## (b) ANNIBOCC closed loop vs number of RBF nodes", "",
              "| nodes | µs/step | × bare mj_step |", "|---:|---:|---:|"]
    for nodes in (50, 150, 500, 1500):
        closed_loop("annibocc", 0.02, nodes=nodes)
        v = best_of(lambda nodes=nodes: closed_loop("annibocc", dur, nodes=nodes), rep)
        lines.append(f"| {nodes} | {v * 1e6:.1f} | {v / bare:.2f} |")

    lines += ["", "## (c) Batched closed loop (BatchANNIBOCC on `twin.batch.BatchTwin`)", "",
              f"MuJoCo's limit: one open-loop `rollout` call of {100 if args.quick else 500} "
              f"steps per rig on {os.cpu_count()} threads (same model).", "",
              "| rigs N | closed loop rig-steps/s | MuJoCo rollout rig-steps/s | fraction |",
              "|---:|---:|---:|---:|"]
    frac_1024 = None
    bdur = 0.05 if args.quick else 0.5
    for n in (1, 64, 1024):
        phys = best_of(lambda n=n: rollout_physics(n, 100 if args.quick else 500), rep)
        loop = best_of(lambda n=n: batch_closed_loop(n, bdur), rep)
        lines.append(f"| {n} | {loop:,.0f} | {phys:,.0f} | {loop / phys:.0%} |")
        if n == 1024:
            frac_1024 = loop / phys
    lines.append("")
    lines.append(f"- Goal: batched closed loop over 1024 rigs ≥ {GOAL_BATCH:.0%} of MuJoCo's "
                 f"batched physics: {frac_1024:.0%} — {_ok(frac_1024 >= GOAL_BATCH)}.")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table and write it (default docs/benchmarks.md)."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--duration", type=float, default=5.0, metavar="S",
                   help="closed-loop run length per timing, s")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    p.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"),
                   help="markdown output path, '-' for stdout only")
    args = p.parse_args(argv)
    report = run(args)
    print(report)
    if args.out != "-":
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(report)
        print(f"written {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
