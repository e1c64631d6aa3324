"""Speed of the twin as ratios that repeat on a shared machine, and the goals they meet.

Every goal is a **ratio to a baseline measured in the same run, interleaved with it**, from
**CPU time** (a busy neighbour slows the wall clock, not the CPU work of this thread) and
the **minimum of many short samples** (as ``timeit``: noise on a shared machine only adds
time). Each figure's **run-to-run spread** is the spread of the same estimate over disjoint,
interleaved blocks of the rounds (block ``b`` holds rounds ``b, b + B, ...``), each block a
smaller run of its own: two runs of the bench agree within about that spread.

(a) single rig, CPU time of the measuring thread (``time.thread_time``) per step: bare
    ``mj_step`` of ``models/heli2dof.xml`` (paper preset, gear slack; a fresh ``MjData`` at
    rest, ctrl 0), ``Twin.step``, and the closed loop (:func:`twin.run.loop.run_closed_loop`,
    1 s runs at 1 kHz, the paper reference) on ``SimRig`` and through ``open_rig("sim:")``
    (SimRig behind the SafeRig safety layer), every round running every case once in a
    shuffled order; with a physical preset (``structure = "physical"``), its twin and closed
    loop beside the ideal one;
(b) logging: the 25 s ``heli2dof simulate`` scenario (ANNIBOCC, ``open_rig("sim:")``) without
    and with the rerun recorder, interleaved; CPU time of the whole process (the recorder's
    sender thread and rerun's encoders included: every cycle logging adds), and the control
    thread's own CPU time;
(c) 1024 rigs on ``mujoco.batch``, CPU time of the calling thread (``Batch`` runs part of the
    work on it and waits, without spinning, for its other threads: on an idle machine that is
    the wall time): the end-to-end loop of ``heli2dof sweep``
    (:func:`twin.sweep.engine.run_samples`: each rig its own drawn parameters, the envelope,
    clamp and metrics) and :func:`twin.plant.batch.run_batch_closed_loop`, each against
    ``Batch.rollout`` of the controls that loop applied on the same batch (the same physics
    work, one open-loop call);
(d) ``heli2dof calibrate`` of a 30 s log at 1 kHz: wall and process CPU time (one sample);
    and of a 35 s, 500 Hz 2-DOF log on the physical ``quanser-aero`` (one sample).
(e) start-up: ``heli2dof --version`` and ``--help`` in fresh interpreters (CPU of the child,
    the minimum of several).

Usage::

    python tools/bench.py                  # a few minutes; prints and writes docs/benchmarks.md
    python tools/bench.py --quick --out -  # a fast smoke run, table to stdout only
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import mujoco
import numpy as np

from controllers import _annibocc_kernel, make_controller, make_reference
from twin.hal import open_rig
from twin.hal.sim import SimRig
from twin.plant.model_builder import build_model
from twin.plant.params import PRESETS
from twin.plant.twin import Twin
from twin.run.loop import run_closed_loop

ROOT = Path(__file__).resolve().parent.parent
GOAL_LOOP = 5.0          # closed-loop ANNIBOCC step, logging off, <= 5x bare mj_step
GOAL_SAFE = 1.10         # the SafeRig layer <= 10 % over the bare SimRig loop
GOAL_LOGGING = 1.15      # logging on <= 15 % more than off, the 25 s scenario
GOAL_BATCH = 0.5         # batched closed loop >= 50 % of MuJoCo's batched physics
GOAL_CALIBRATE_S = 60.0  # heli2dof calibrate of a 30 s, 1 kHz log <= 60 s
GOAL_VERSION_S = 0.3     # heli2dof --version <= 0.3 s (a fresh interpreter's CPU)
GOAL_HELP_S = 0.5        # heli2dof --help <= 0.5 s
GOAL_CALIBRATE_PHYSICAL_S = 120.0  # ... of a 35 s, 500 Hz 2-DOF log, physical base <= 120 s
#: The physical preset of issue 19 (its row is left out while it does not exist).
PHYSICAL = "quanser-aero"


# ---------------------------------------------------------------------- statistics
def ratio_of_mins(num: Sequence[float], den: Sequence[float]) -> float:
    """min(num) / min(den): the timeit estimate of a ratio of two costs."""
    return float(min(num) / min(den))


def ratio_of_unit_mins(num: Sequence[np.ndarray], den: Sequence[np.ndarray]) -> float:
    """:func:`per_unit_min` of ``num`` over that of ``den``."""
    return per_unit_min(num) / per_unit_min(den)


def block_spread(num: Sequence[float], den: Sequence[float], blocks: int,
                 stat: Callable[[Sequence[float], Sequence[float]], float] = ratio_of_mins
                 ) -> tuple[list[float], float]:
    """The estimate of each of ``blocks`` interleaved blocks of rounds, and their spread
    (max - min) / min in percent: what two smaller runs of the bench would disagree by."""
    n = len(num)
    b = max(1, min(blocks, n))
    vals = [stat(num[i::b], den[i::b]) for i in range(b)]
    return vals, 100.0 * (max(vals) - min(vals)) / min(vals)


def _fmt_spread(vals: list[float], spread: float, fmt: str = ".2f") -> str:
    return f"{spread:.1f} % ({', '.join(f'{v:{fmt}}' for v in vals)})"


# ---------------------------------------------------------------------- single rig
#: Steps per timed window: every sample is a deterministic run, so window j of every round
#: does the same work, and its cost is taken as its minimum over the rounds.
WINDOW = 50


def per_unit_min(samples: Sequence[np.ndarray]) -> float:
    """Cost per step from rounds of per-window CPU times (each (W,) array the same work):
    the sum over windows of each window's minimum over the rounds, per step."""
    a = np.asarray(samples)
    return float(a.min(axis=0).sum() / (a.shape[1] * WINDOW))


class BareStep:
    """CPU seconds of every WINDOW bare ``mj_step`` of a preset's model from a Python loop
    (a fresh state at rest, ctrl 0: every round the same trajectory)."""

    def __init__(self, preset: str, n: int) -> None:
        self.model = build_model(PRESETS[preset])
        self.data = mujoco.MjData(self.model)
        self.n = n

    def __call__(self) -> np.ndarray:
        m, d, step, clock = self.model, self.data, mujoco.mj_step, time.thread_time
        mujoco.mj_resetData(m, d)
        out = np.empty(self.n // WINDOW)
        inner = range(WINDOW)
        for j in range(len(out)):
            t0 = clock()
            for _ in inner:
                step(m, d)
            out[j] = clock() - t0
        return out


class TwinStep:
    """CPU seconds of every WINDOW :meth:`Twin.step` with a constant command (backlash on)."""

    def __init__(self, preset: str, n: int) -> None:
        self.twin = Twin(preset)
        self.u = np.array([80.0, 5.0]) if preset == "paper" else np.array(
            [0.5 * float(PRESETS[preset].voltage_limits[0]), 0.0])
        self.n = n

    def __call__(self) -> np.ndarray:
        tw, u, clock = self.twin, self.u, time.thread_time
        tw.reset()
        out = np.empty(self.n // WINDOW)
        inner = range(WINDOW)
        for j in range(len(out)):
            t0 = clock()
            for _ in inner:
                tw.step(u)
            out[j] = clock() - t0
        return out


class Calls:
    """CPU seconds of every WINDOW calls of ``fn(k)`` (k = 0, 1, ...; ``reset()`` first): one
    part of a closed-loop step on its own, for the breakdown of (a)."""

    def __init__(self, fn: Callable[[int], object], n: int,
                 reset: Callable[[], object] | None = None) -> None:
        self.fn, self.n, self.reset = fn, n, reset

    def __call__(self) -> np.ndarray:
        fn, clock = self.fn, time.thread_time
        if self.reset is not None:
            self.reset()
        out = np.empty(self.n // WINDOW)
        for j in range(len(out)):
            k0 = j * WINDOW
            t0 = clock()
            for k in range(k0, k0 + WINDOW):
                fn(k)
            out[j] = clock() - t0
        return out


def step_parts(n: int) -> dict[str, Calls]:
    """The parts of a closed-loop ANNIBOCC step on the paper preset, each alone: the rig's
    read and write with and without the safety layer, the reference sample, the law, the run
    log's row. Their sum is close to the closed loop's figure, less the loop's own work."""
    from twin.run.runlog import RunLog

    plant = PRESETS["paper"]
    u = np.array([1.0, 0.5])
    sim, safe = SimRig(plant), open_rig("sim:", params=plant)
    for r in (sim, safe):
        r.open()
        r.arm()
    ref = make_reference("paper")
    ctl = make_controller("annibocc", plant.model(), plant.control_period)
    sample, r0 = safe.read(), ref(0.0)
    out = ctl.compute(0.0, sample.state, r0)
    runlog = RunLog(n + 1)
    period = plant.control_period

    def rw(rig: object) -> Callable[[int], None]:
        read, write = rig.read, rig.write  # type: ignore[attr-defined]

        def f(_k: int) -> None:
            read()
            write(u)
        return f

    def law(k: int) -> object:
        return ctl.compute(k * period, sample.state, r0)

    def row(k: int) -> None:
        runlog.put_step(k, k * period, sample, r0, out, out.u_d, 0.0, 0.0)

    return {"part:sim_read": Calls(lambda _k: sim.read(), n),
            "part:sim_rw": Calls(rw(sim), n, lambda: (sim.open(), sim.arm())),
            "part:safe_rw": Calls(rw(safe), n, lambda: (safe.open(), safe.arm())),
            "part:reference": Calls(lambda k: ref(k * period), n),
            "part:law": Calls(law, n, ctl.reset),
            "part:runlog": Calls(row, n)}


class _WindowClock:
    """A StepSink that reads the thread's CPU clock every WINDOW steps (its cost, a call and
    a modulo per step, about 0.1 us, is inside the figures)."""

    def __init__(self) -> None:
        self.ticks: list[float] = []

    def start(self, meta: dict, runlog: object) -> None:
        self.ticks = [time.thread_time()]

    def update(self, k: int) -> None:
        if k % WINDOW == WINDOW - 1:
            self.ticks.append(time.thread_time())

    def finish(self, result: object) -> None:
        """Nothing to close."""


class Loop:
    """CPU seconds of every WINDOW steps of :func:`run_closed_loop` (the rig and controller
    are made once; every round re-opens the rig and resets the controller, as a new run
    does, so every round repeats the same trajectory)."""

    def __init__(self, controller: str, duration: float, *, preset: str = "paper",
                 safe: bool = False, **gains: object) -> None:
        plant = PRESETS[preset]
        self.ctl = make_controller(controller, plant.model(), plant.control_period, **gains)
        self.rig = open_rig("sim:", params=plant) if safe else SimRig(plant)
        self.ref = make_reference("paper")
        self.duration = duration
        self.name = controller

    def __call__(self) -> np.ndarray:
        clock = _WindowClock()
        res = run_closed_loop(self.ctl, self.rig, self.ref, self.duration, sink=clock)
        if res.stopped_early:
            raise RuntimeError(f"{self.name}: benchmark run stopped early: {res.stop_reason}")
        return np.diff(clock.ticks)


def interleaved(cases: dict[str, Callable[[], float]], rounds: int,
                seed: int = 0) -> dict[str, list[float]]:
    """Every case once per round, in an order shuffled per round; all samples per case."""
    out: dict[str, list[float]] = {k: [] for k in cases}
    order = list(cases)
    rng = random.Random(seed)
    for _ in range(rounds):
        rng.shuffle(order)
        for key in order:
            out[key].append(cases[key]())
    return out


# ---------------------------------------------------------------------- logging
def scenario_run(duration: float, rrd: Path | None) -> tuple[float, float, float]:
    """Process CPU, control-thread CPU and wall time (s) of the ``heli2dof simulate`` paper
    scenario, recording to ``rrd`` when given (the recorder's creation, final flush and close
    included)."""
    from twin.plant.params import load_params
    from twin.recording.recorder import recorder_for_cli
    from twin.run.scenario import run_metadata

    plant = load_params("paper")
    controller = make_controller("annibocc", plant.model(), plant.control_period,
                                 rng=np.random.default_rng(0))
    reference = make_reference("paper")
    rig = open_rig("sim:", params=plant, backlash=True)
    meta = run_metadata(controller=controller, plant=plant, nominal=plant, reference=reference,
                        duration=duration, rig_uri="sim:", backlash=True, seed=0)
    p0, c0, w0 = time.process_time(), time.thread_time(), time.perf_counter()
    sink = None if rrd is None else recorder_for_cli(rrd_path=rrd, model_params=plant)
    result = run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta)
    out = (time.process_time() - p0, time.thread_time() - c0, time.perf_counter() - w0)
    if result.stopped_early:
        raise RuntimeError(f"logging benchmark run stopped early: {result.stop_reason}")
    return out


def logging_rounds(duration: float, rounds: int) -> dict[str, list[float]]:
    """Interleaved off/on scenario runs (the order alternates per round)."""
    keys = ("proc", "thread", "wall")
    out = {f"{side}:{k}": [] for side in ("off", "on") for k in keys}
    with tempfile.TemporaryDirectory() as tmp:
        scenario_run(0.2, None)
        scenario_run(0.2, Path(tmp) / "warmup.rrd")
        size = 0
        for i in range(rounds):
            for side in (("off", "on") if i % 2 == 0 else ("on", "off")):
                rrd = Path(tmp) / f"r{i}.rrd" if side == "on" else None
                for k, v in zip(keys, scenario_run(duration, rrd), strict=True):
                    out[f"{side}:{k}"].append(v)
                if rrd is not None:
                    size = rrd.stat().st_size
                    rrd.unlink()
    out["rrd_bytes"] = [float(size)]
    return out


# ---------------------------------------------------------------------- batch
def _timed_batch_class() -> type:
    """A :class:`~twin.plant.batch.BatchTwin` that clocks its ``with`` block (the stepping
    loop, not the construction of the rigs' models) and can keep the controls it applied."""
    from twin.plant.batch import BatchTwin

    class TimedBatch(BatchTwin):
        last: TimedBatch | None = None
        #: every batch made since the case last cleared it (a sweep runs one per batch)
        made: list[TimedBatch] = []
        capture = False

        def __init__(self, *a: object, **k: object) -> None:
            self.controls: list[np.ndarray] = []
            self.cpu = self.wall = 0.0
            self.initial: np.ndarray | None = None
            super().__init__(*a, **k)
            TimedBatch.last = self
            TimedBatch.made.append(self)

        def reset(self, *a: object, **k: object) -> None:
            super().reset(*a, **k)
            self.initial = self.state.copy()
            self.controls.clear()

        def __enter__(self) -> TimedBatch:
            self._t = (time.thread_time(), time.perf_counter())
            return self

        def __exit__(self, *exc: object) -> None:
            self.cpu = time.thread_time() - self._t[0]
            self.wall = time.perf_counter() - self._t[1]
            super().__exit__(*exc)

        def _step_batch(self, ids: np.ndarray | None) -> np.ndarray | None:
            if TimedBatch.capture:
                self.controls.append(np.array(self._ctrl))
            return super()._step_batch(ids)

        def replay(self) -> float:
            """Calling-thread CPU of one ``Batch.rollout`` of the kept controls from the
            run's initial states, on this batch (the same per-rig models)."""
            ctrl = np.ascontiguousarray(np.stack(self.controls, axis=1))
            super().reset(self.initial)
            b = self._batch
            t0 = time.thread_time()
            b.rollout(ctrl.shape[1], control=ctrl, record=())
            return time.thread_time() - t0

    return TimedBatch


def sweep_loop_case(n_rigs: int, duration: float, batch_size: int | None = None
                    ) -> Callable[[bool], tuple[float, float, int]]:
    """One sample of what ``heli2dof sweep -n N`` runs on the local backend: each batch of
    ``spec.batches()`` through :func:`twin.sweep.engine.run_batch` (ANNIBOCC, ±20 % drawn
    rigs; ``batch_size`` None: the command's default): (loop CPU s, replay CPU s, rig-steps),
    summed over the batches. The loop is each batch's stepping loop (the rigs' models are
    built before it, as every sweep builds them)."""
    from twin.sweep import engine
    from twin.sweep.sampling import SweepSpec

    kw = {} if batch_size is None else {"batch_size": batch_size}
    spec = SweepSpec(controller="annibocc", n=n_rigs, duration=duration, **kw)
    timed = _timed_batch_class()

    def sample(capture: bool) -> tuple[float, float, int]:
        real = engine.BatchTwin
        engine.BatchTwin = timed
        timed.capture = capture
        timed.made = []
        try:
            for indices in spec.batches():
                engine.run_batch(spec, indices)
        finally:
            engine.BatchTwin = real
            timed.capture = False
        made = timed.made
        steps = round(duration / spec.nominal().control_period) * n_rigs
        cpu = sum(bt.cpu for bt in made)
        replay = sum(bt.replay() for bt in made) if capture else float("nan")
        return cpu, replay, steps

    sample.batch_size = spec.batch_size  # type: ignore[attr-defined]
    return sample


def batch_loop_case(n_rigs: int, duration: float) -> Callable[[bool], tuple[float, float, int]]:
    """One sample of :func:`run_batch_closed_loop` (BatchANNIBOCC, paper rigs)."""
    from controllers import controller_entry
    from twin.plant.batch import run_batch_closed_loop

    plant = PRESETS["paper"]
    timed = _timed_batch_class()
    ctl = controller_entry("annibocc").build_batch(plant.model(), plant.control_period, n_rigs)
    bt = timed(plant, n_rigs)
    ref = make_reference("paper")
    run_batch_closed_loop(ctl, bt, ref, 0.02, record=False)

    def sample(capture: bool) -> tuple[float, float, int]:
        timed.capture = capture
        try:
            bt.reset()
            t0 = time.thread_time()
            run_batch_closed_loop(ctl, bt, ref, duration, record=False)
            cpu = time.thread_time() - t0
        finally:
            timed.capture = False
        steps = round(duration / plant.control_period) * n_rigs
        return cpu, (bt.replay() if capture else float("nan")), steps

    return sample


def batch_rounds(case: Callable[[bool], tuple[float, float, int]], rounds: int
                 ) -> dict[str, list[float]]:
    """Loop and replay CPU per rig-step, each round one loop (its controls kept) and the
    replay of them right after."""
    loop, phys = [], []
    for _ in range(rounds):
        cpu, replay, steps = case(True)
        loop.append(cpu / steps)
        phys.append(replay / steps)
    return {"loop": loop, "physics": phys}


# ---------------------------------------------------------------------- calibrate
def calibrate_fit(seconds: float, tmp: Path) -> tuple[float, float, float]:
    """Wall and process CPU time of ``heli2dof calibrate`` on an AERO-style pitch step of
    ``seconds`` at 1 kHz (``tools/aero_step_csv.py``), and the fit percent it reached."""
    import json
    import subprocess

    from twin.cli.main import main as heli2dof

    csv = tmp / "aero.csv"
    subprocess.run([sys.executable, str(ROOT / "tools" / "aero_step_csv.py"), str(csv),
                    "--duration", str(seconds)], check=True, capture_output=True)
    summary = tmp / "calibrate.json"
    p0, t0 = time.process_time(), time.perf_counter()
    heli2dof(["calibrate", str(csv), "--params", "paper", "--lock", "yaw", "--columns",
              "time=time,Vp=pitch_voltage,theta=pitch_angle", "--out", str(tmp / "fit.toml"),
              "--summary", str(summary), "--quiet"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - p0
    fit = json.loads(summary.read_text())["fit_percent"]["pitch"]
    return wall, cpu, fit


# ---------------------------------------------------------------------- start-up
def start_time(argv: list[str], repeats: int) -> tuple[float, float]:
    """Minimum CPU (user + system, of the child) and minimum wall time (s) of ``heli2dof
    ARGV`` in a fresh interpreter, as the console script starts it (``python -X importtime
    -c ...`` shows where the time goes)."""
    import resource
    import subprocess

    code = "import sys; from twin.cli.main import main; sys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    cpus, walls = [], []
    for _ in range(repeats):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, check=True,
                       env=env)
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return min(cpus), min(walls)


def _startup_section(args: argparse.Namespace, lines: list[str], goals: list[str]) -> None:
    """Section (e)."""
    rep = 3 if args.quick else args.start_repeats
    (v_cpu, v_wall), (h_cpu, h_wall) = (start_time(a, rep) for a in (["--version"],
                                                                     ["--help"]))
    lines += ["## (e) Start-up", "",
              f"`heli2dof --version` {v_cpu:.3f} s CPU ({v_wall:.3f} s wall), `heli2dof --help` "
              f"{h_cpu:.3f} s CPU ({h_wall:.3f} s wall): the minimum of {rep} fresh "
              "interpreters each (`python -c` of the console script's entry point).", ""]
    goals.append(f"| `heli2dof --version` ≤ {GOAL_VERSION_S:g} s, `--help` ≤ {GOAL_HELP_S:g} s "
                 f"(CPU of a fresh interpreter) | {v_cpu:.3f} s, {h_cpu:.3f} s | — | "
                 f"{_ok(v_cpu <= GOAL_VERSION_S and h_cpu <= GOAL_HELP_S)} |")
def calibrate_physical_fit(seconds: float, tmp: Path) -> tuple[float, float, dict]:
    """Wall and process CPU time of ``heli2dof calibrate --params quanser-aero`` on a 2-DOF
    open-loop log of ``seconds`` at 500 Hz, both axes free (``tools/aero_2dof_csv.py``: 10 V
    main, then 10 V tail, from the published unit-F file), and the fit percent per axis."""
    import json
    import subprocess

    from twin.cli.main import main as heli2dof

    csv = tmp / "aero2dof.csv"
    subprocess.run([sys.executable, str(ROOT / "tools" / "aero_2dof_csv.py"), str(csv),
                    "--duration", str(seconds)], check=True, capture_output=True)
    summary = tmp / "calibrate_physical.json"
    p0, t0 = time.process_time(), time.perf_counter()
    heli2dof(["calibrate", str(csv), "--params", PHYSICAL, "--columns",
              "time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle",
              "--out", str(tmp / "fit_physical.toml"), "--summary", str(summary), "--quiet"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - p0
    return wall, cpu, json.loads(summary.read_text())["fit_percent"]


# ---------------------------------------------------------------------- report
NOTES = [
    "## Notes", "",
    "- Method. On a shared 2-core machine (load average 10-20 while 8 engineers work) the wall "
    "time of a run moves by 2-4x between runs; the CPU time of the measuring thread moves far "
    "less, and the minimum over the rounds of each identical unit of work (a 50-step window of "
    "a deterministic run) drops what remains (a window hit by an interrupt or by a busy sibling "
    "hyperthread). Under load every absolute figure is slower than on an idle machine (cache "
    "and SMT contention inflate CPU time too); the ratios move much less. `median` in (a) is "
    "the plain per-run mean, for comparison.",
    "- Load. The ratios repeat within a few percent between consecutive runs, but can move "
    "by about 10 % between sessions at other loads (the ANNIBOCC loop on the same code: "
    "6.49x at load average about 1, 6.00-6.10x at 12-18): contention on the shared cores "
    "does not slow interpreted Python and MuJoCo's C alike. To judge a change to a step "
    "path, count instructions instead (`python tools/step_instructions.py`, callgrind: the "
    "same on any load), before and after on the same part.",
    "- SafeRig (a). The layer's own cost per closed-loop step, in instructions (`python "
    "tools/step_instructions.py loop safe_loop`, callgrind: the same on any load): 14 628 "
    "on main ae8cd43 (93 044 and 107 672, +15.7 %), 10 785 after the one envelope test "
    "(+11.6 %; `sim`/`safe`: 14 780 -> 10 715). What it still does per step: two Python "
    "frames and `Envelope.violation`'s, two `tolist`s, the copy of the command (the layer's "
    "own array: a backend may keep it), the three flags in the backend's dict, four chained "
    "float comparisons each for the envelope and the limits (bounds clipped to the finite "
    "floats, so they refuse NaN and inf too) and one for the watchdog's deadline. The three "
    "`StateSample` attribute loads of `SafeRig.read` cost about 290 instructions each, not "
    "about 30: the sample's `__dict__`, filled through `self.__dict__`, is a split dict, on "
    "which CPython 3.11's specialised attribute load deoptimises every time (every sample "
    "attribute in the loop and the run log pays it, about 13 a step). In `tools/bench.py "
    "--sections a` (40 rounds), before and after interleaved at load 18-45 (2026-12-21 "
    "01:12-01:14): +11.6 %, +11.7 % on ae8cd43; +7.1 %, +7.9 % after (spreads 0.6-1.0 %).",
    "- The closed-loop figures include the bench's own window clock (a sink called every step, "
    "about 0.1 µs). A closed-loop step is `Twin.step` (`mj_step`, in contact with the gear "
    "slack more often than the bare step at rest, plus the gear copy and the checks), the "
    "law's call, the reference sample, the rig's sample and the run log's row: each a few "
    "Python objects and small arrays.",
    "- Logging (b): the recorder writes six entities of stored SI series every step (44 "
    "values), the viewer's degree copies in `/display/<ax>` every 10th step (layout `/4`, "
    "`docs/recording.md`), the 3D rig every 10th step, "
    "two blueprints (the first rows' and the "
    "final one with legends placed on the whole run) and the summary. The process figure "
    "counts every thread (the recorder's sender and rerun's encoders); on an idle 2-core "
    "machine part of it overlaps the control thread, whose own figure is the lower bound. "
    "The recorder's own work, counted (callgrind, a warm recording of the 25 s run log, "
    "rerun's threads included; `docs/recording.md`): 994.7 M instructions at layout `/3`, "
    "893.0 M at `/4` (LZ4 388.5 M -> 293.8 M). Timed against main interleaved (this "
    "scenario, three processes each, load 8.6-9.5): +26.5 to +35.1 % on `/3`, +33.3 to "
    "+46.8 % on `/4`: the load's spread hides the change.",
    "- Batch (c): the goal's baseline is MuJoCo's batch engine on the same batch (the same "
    "per-rig models) replaying the controls the loop applied, in one `rollout` call; the loop "
    "adds the law's arithmetic over 1024 rigs, one `Batch.step` call per control step with the "
    "gear copy, and the sweep's envelope, clamp and metrics. The loop is what `heli2dof sweep` "
    "runs per batch (its rigs' models are built before it, and are not in the figure). Of the "
    "loop, ANNIBOCC's batched kernel (one thread, 150 RBF nodes per rig) costs about as much "
    "per rig-step as the calling thread's share of the physics (cProfile, 1024 rigs: 0.33 s "
    "of 200 steps against 0.45 s in `Batch.step`), the rest of the sweep's step about a "
    "tenth: the law bounds this ratio near 1/2.",
    "",
]


def machine() -> dict[str, str]:
    """Machine and versions for the header."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    numba = _annibocc_kernel.numba.__version__ if _annibocc_kernel.AVAILABLE else "not installed"
    import rerun

    return {"cpu": f"{cpu}, {os.cpu_count()} logical CPUs", "os": platform.platform(),
            "python": platform.python_version(), "mujoco": mujoco.__version__,
            "numpy": np.__version__, "numba": numba, "rerun": rerun.__version__}


def _ok(flag: bool) -> str:
    return "met" if flag else "**not met**"


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _has_physical() -> bool:
    p = PRESETS.get(PHYSICAL)
    return p is not None and getattr(p, "structure", "ideal") == "physical"


def run(args: argparse.Namespace) -> str:
    """Measure everything; return the markdown report."""
    quick = args.quick
    rounds = max(1, args.repeats)
    blocks = max(1, min(args.blocks, rounds))
    load0 = _load()
    t_start = time.perf_counter()
    n_bare = 500 if quick else 2000
    dur = 0.1 if quick else args.duration
    physical = _has_physical()

    # (a) single rig -----------------------------------------------------------------
    cases: dict[str, Callable[[], float]] = {
        "bare": BareStep("paper", n_bare), "twin": TwinStep("paper", n_bare),
        "loop:annibocc": Loop("annibocc", dur), "safe:annibocc": Loop("annibocc", dur, safe=True),
    }
    for name in ("smc", "lqr", "pid"):
        cases[f"loop:{name}"] = Loop(name, dur)
    if _annibocc_kernel.AVAILABLE:
        cases["numpy:annibocc"] = Loop("annibocc", dur, backend="numpy")
    if physical:
        cases["bare:physical"] = BareStep(PHYSICAL, n_bare)
        cases["twin:physical"] = TwinStep(PHYSICAL, n_bare)
        # LQR+I: ANNIBOCC's paper gains breach k_a on this plant within the first second
        cases["loop:physical"] = Loop("lqr", dur, preset=PHYSICAL)
    cases.update(step_parts(n_bare))
    for fn in cases.values():  # warm-up: numba cache load, imports, first-touch memory
        fn()
    s = interleaved(cases, rounds)
    U = ratio_of_unit_mins
    bare = s["bare"]
    labels = {"bare": "bare `mj_step` (paper model, 6 dof, 4 actuators)",
              "twin": "`Twin.step` (paper, backlash on, 1 substep)",
              "loop:annibocc": "closed loop `annibocc`, `SimRig`",
              "safe:annibocc": "closed loop `annibocc`, `open_rig(\"sim:\")` (SimRig + SafeRig)",
              "loop:smc": "closed loop `smc`, `SimRig`", "loop:lqr": "closed loop `lqr`, `SimRig`",
              "loop:pid": "closed loop `pid`, `SimRig`",
              "numpy:annibocc": "closed loop `annibocc`, numpy backend, `SimRig`",
              "bare:physical": f"bare `mj_step` of the `{PHYSICAL}` model (physical structure)",
              "twin:physical": f"`Twin.step` (`{PHYSICAL}`, per control step)",
              "loop:physical": f"closed loop `lqr` on `{PHYSICAL}`, `SimRig` (per control "
                               "step)"}
    m = machine()
    lines = ["# Benchmarks", "",
             "Measured by `python tools/bench.py`. Every ratio is to a baseline measured in the "
             "same run, interleaved with it, from CPU time, as the ratio of the minima of many "
             "short samples; its **spread** is that of the same estimate over "
             f"{blocks} disjoint interleaved blocks of the rounds (what two shorter runs "
             "disagree by). See the docstring of `tools/bench.py`.", "",
             f"- machine: {m['cpu']}; {m['os']}",
             f"- versions: Python {m['python']}, MuJoCo {m['mujoco']}, numpy {m['numpy']}, "
             f"numba {m['numba']}, rerun {m['rerun']}",
             f"- load average (1, 5, 15 min): {load0} at the start", "",
             "## (a) Single rig: CPU time per step (`time.thread_time`)", "",
             f"{rounds} interleaved rounds (order shuffled per round); bare and `Twin.step` "
             f"samples of {n_bare} steps, closed loops of {dur:g} s at 1 kHz (paper reference); "
             f"every {WINDOW} steps timed, each window's cost its minimum over the rounds (the "
             "same work each round), summed: **µs/step**; **median**: the median round's "
             "own mean.",
             "", "| what | µs/step | median | × bare mj_step | spread |",
             "|---|---:|---:|---:|---:|"]
    for key, v in s.items():
        if key.startswith("part:"):
            continue
        vals, spread = block_spread(v, bare, blocks, U)
        mean = float(np.median([np.sum(r) for r in v])) / (len(v[0]) * WINDOW)
        lines.append(f"| {labels[key]} | {per_unit_min(v) * 1e6:.2f} | {mean * 1e6:.2f} | "
                     f"{ratio_of_unit_mins(v, bare):.2f} | {spread:.1f} % |")
    lines += ["", "Parts of the closed-loop ANNIBOCC step on the paper preset, each alone in the "
              f"same rounds ({n_bare} calls a sample; the read and write of a rig at rest, the "
              "law at a fixed state):", "", "| part | µs/call | × bare mj_step | spread |",
              "|---|---:|---:|---:|"]
    part = {k: per_unit_min(v) for k, v in s.items() if k.startswith("part:")}
    twin_step, b0 = per_unit_min(s["twin"]), per_unit_min(bare)
    rows = [("`SimRig.read` (the sample: state, measurement, tau, flags)", "part:sim_read"),
            ("`SimRig` read + write (write = `Twin.step`)", "part:sim_rw"),
            ("`open_rig(\"sim:\")` read + write (SafeRig over SimRig)", "part:safe_rw"),
            ("reference sample (`paper` sinusoid)", "part:reference"),
            ("law: `annibocc` `compute` (numba kernel)", "part:law"),
            ("run log row (`RunLog.put_step`)", "part:runlog")]
    for label, key in rows:
        lines.append(f"| {label} | {part[key] * 1e6:.2f} | {U(s[key], bare):.2f} | "
                     f"{block_spread(s[key], bare, blocks, U)[1]:.1f} % |")
    lines.append(f"| the SafeRig layer alone (the two rows above it, subtracted) | "
                 f"{(part['part:safe_rw'] - part['part:sim_rw']) * 1e6:.2f} | "
                 f"{(part['part:safe_rw'] - part['part:sim_rw']) / b0:.2f} | |")
    lines.append(f"| `Twin.step` above bare `mj_step` | {(twin_step - b0) * 1e6:.2f} | "
                 f"{twin_step / b0 - 1:.2f} | |")
    goals: list[str] = []
    r_loop = ratio_of_unit_mins(s["loop:annibocc"], bare)
    goals.append(f"| ANNIBOCC closed loop (`SimRig`) ≤ {GOAL_LOOP:g}× bare `mj_step` | "
                 f"{r_loop:.2f}× | "
                 f"{_fmt_spread(*block_spread(s['loop:annibocc'], bare, blocks, U))} | "
                 f"{_ok(r_loop <= GOAL_LOOP)} |")
    r_safe_loop = ratio_of_unit_mins(s["safe:annibocc"], bare)
    goals.append(f"| ANNIBOCC closed loop through `open_rig(\"sim:\")` ≤ {GOAL_LOOP:g}× bare "
                 f"`mj_step` | {r_safe_loop:.2f}× | "
                 f"{_fmt_spread(*block_spread(s['safe:annibocc'], bare, blocks, U))} | "
                 f"{_ok(r_safe_loop <= GOAL_LOOP)} |")
    r_safe = ratio_of_unit_mins(s["safe:annibocc"], s["loop:annibocc"])
    sv, ss = block_spread(s["safe:annibocc"], s["loop:annibocc"], blocks, U)
    goals.append(f"| SafeRig layer ≤ +{100 * (GOAL_SAFE - 1):.0f} % over the bare `SimRig` loop | "
                 f"{100 * (r_safe - 1):+.1f} % | {ss:.1f} % "
                 f"({', '.join(f'{100 * (v - 1):+.1f} %' for v in sv)}) | "
                 f"{_ok(r_safe <= GOAL_SAFE)} |")
    lines.append("")
    if physical:
        tw = ratio_of_unit_mins(s["twin:physical"], s["twin"])
        tw_spread = block_spread(s["twin:physical"], s["twin"], blocks, U)[1]
        sub = cases["twin:physical"].twin.n_substeps
        lines += [f"Physical structure (`{PHYSICAL}`, {sub} physics substeps per control step "
                  f"of {PRESETS[PHYSICAL].control_period * 1e3:g} ms; the paper twin: 1 of 1 ms): "
                  f"`Twin.step` costs {tw:.2f}× the ideal paper twin's per control step "
                  f"(spread {tw_spread:.1f} %), {tw / sub:.2f}× per physics substep; its bare "
                  f"`mj_step` {U(s['bare:physical'], bare):.2f}× the paper model's. Closed loop "
                  f"(LQR+I, `SimRig`): the physical twin "
                  f"{U(s['loop:physical'], bare):.2f}× the paper bare `mj_step` per control step "
                  f"({U(s['loop:physical'], s['bare:physical']) / sub:.2f}× the {sub} bare "
                  f"`mj_step`s of its own model a control step holds), the ideal paper twin "
                  f"{U(s['loop:lqr'], bare):.2f}×.", ""]
    else:
        lines += [f"(no `{PHYSICAL}` preset with the physical structure in this tree: its rows "
                  "are left out)", ""]

    if "b" in args.sections:
        _logging_section(args, lines, goals)
    if "c" in args.sections:
        _batch_section(args, lines, goals)
    if "d" in args.sections and not args.no_calibrate:
        _calibrate_section(args, lines, goals)
    if "e" in args.sections:
        _startup_section(args, lines, goals)
    lines += ["## Goals", "", "| goal | measured | run-to-run spread (per block) | status |",
              "|---|---:|---|---|", *goals, "",
              f"Load average (1, 5, 15 min): {load0} at the start, {_load()} at the end; the "
              f"bench took {time.perf_counter() - t_start:.0f} s.", "", *NOTES]
    return "\n".join(lines)


def _logging_section(args: argparse.Namespace, lines: list[str], goals: list[str]) -> None:
    """Section (b)."""
    from twin.run.scenario import PAPER_DURATION_S

    quick = args.quick

    long_dur = 1.0 if quick else PAPER_DURATION_S
    log_rounds = 1 if quick else args.log_repeats
    lg = logging_rounds(long_dur, log_rounds)
    r_log = ratio_of_mins(lg["on:proc"], lg["off:proc"])
    lv, ls = block_spread(lg["on:proc"], lg["off:proc"], min(2, log_rounds))
    r_thr = ratio_of_mins(lg["on:thread"], lg["off:thread"])
    r_wall = ratio_of_mins(lg["on:wall"], lg["off:wall"])
    lines += ["## (b) Logging: the 25 s `heli2dof simulate` scenario", "",
              f"ANNIBOCC through `open_rig(\"sim:\")`, {long_dur:g} s at 1 kHz, off and on (rerun "
              f"`.rrd`) interleaved, {log_rounds} rounds; the recorder's creation, final flush "
              "and close included.", "",
              "| | off (min) | on (min) | on / off |", "|---|---:|---:|---:|",
              f"| process CPU, every thread (the goal's figure) | {min(lg['off:proc']):.3f} s | "
              f"{min(lg['on:proc']):.3f} s | {100 * (r_log - 1):+.1f} % |",
              f"| control thread CPU | {min(lg['off:thread']):.3f} s | "
              f"{min(lg['on:thread']):.3f} s | {100 * (r_thr - 1):+.1f} % |",
              f"| wall time (noise under load) | {min(lg['off:wall']):.3f} s | "
              f"{min(lg['on:wall']):.3f} s | {100 * (r_wall - 1):+.1f} % |", "",
              f"The `.rrd` file: {lg['rrd_bytes'][0] / 1e6:.1f} MB.", ""]
    goals.append(f"| logging ≤ +{100 * (GOAL_LOGGING - 1):.0f} % on the {long_dur:g} s scenario "
                 f"(process CPU) | {100 * (r_log - 1):+.1f} % | {ls:.1f} % "
                 f"({', '.join(f'{100 * (v - 1):+.1f} %' for v in lv)}) | "
                 f"{_ok(r_log <= GOAL_LOGGING)} |")



def _batch_section(args: argparse.Namespace, lines: list[str], goals: list[str]) -> None:
    """Section (c)."""
    quick = args.quick
    n_rigs = 1024
    bdur = 0.02 if quick else args.batch_duration
    b_rounds = 1 if quick else args.batch_repeats
    lines += [f"## (c) {n_rigs} rigs on `mujoco.batch`: CPU time of the calling thread", "",
              f"{round(bdur * 1000)} control steps per rig, {os.cpu_count()} threads; each "
              f"round one loop and the `Batch.rollout` replay of its controls on the same batch "
              f"(physics only), {b_rounds} rounds.", "",
              "| rigs N | loop | loop µs/rig-step (min) | physics (replay) µs/rig-step (min) | "
              "loop / physics rate | spread |", "|---:|---|---:|---:|---:|---:|"]
    frac_sweep = float("nan")
    sweep = sweep_loop_case(n_rigs, bdur)
    default_b = sweep.batch_size  # type: ignore[attr-defined]
    nb = -(-n_rigs // default_b)
    cases = [(f"`heli2dof sweep -n {n_rigs}` (its default `--batch-size {default_b}`: "
              f"{nb} batch{'es' if nb > 1 else ''} of `run_batch`, drawn ±20 % rigs)", sweep)]
    if default_b != n_rigs:
        cases.append((f"`heli2dof sweep -n {n_rigs} --batch-size {n_rigs}` (one batch)",
                      sweep_loop_case(n_rigs, bdur, n_rigs)))
    cases.append(("`run_batch_closed_loop` (paper rigs, one batch)",
                  batch_loop_case(n_rigs, bdur)))
    for i, (label, case) in enumerate(cases):
        case(False)  # warm-up
        br = batch_rounds(case, b_rounds)
        frac = ratio_of_mins(br["physics"], br["loop"])
        fv, fs = block_spread(br["physics"], br["loop"], min(2, b_rounds))
        lines.append(f"| {n_rigs} | {label} | {min(br['loop']) * 1e6:.3f} | "
                     f"{min(br['physics']) * 1e6:.3f} | {frac:.0%} | {fs:.1f} % |")
        if i == 0:
            frac_sweep, sweep_spread = frac, (fv, fs)
    lines += ["", "`rollout` is one call of MuJoCo's batch engine for the whole run (no Python "
              "per step); the loops call `Batch.step` once per control step.", ""]
    goals.append(f"| `heli2dof sweep -n {n_rigs}` loop ≥ {GOAL_BATCH:.0%} of "
                 f"`mujoco.batch` physics (same controls replayed) | {frac_sweep:.0%} | "
                 f"{sweep_spread[1]:.1f} % ({', '.join(f'{v:.0%}' for v in sweep_spread[0])}) "
                 f"| {_ok(frac_sweep >= GOAL_BATCH)} |")



def _calibrate_section(args: argparse.Namespace, lines: list[str], goals: list[str]) -> None:
    """Section (d)."""
    with tempfile.TemporaryDirectory() as tmp:
        cal_s = 5.0 if args.quick else 30.0
        wall, cpu, fit = calibrate_fit(cal_s, Path(tmp))
    lines += ["## (d) Calibration", "",
              f"`heli2dof calibrate` of an AERO-style pitch step ({cal_s:g} s at 1 kHz, "
              "`tools/aero_step_csv.py`, yaw locked, base `paper`), one sample: "
              f"{cpu:.1f} s process CPU, {wall:.1f} s wall; fit {fit:.1f} %.", ""]
    goals.append(f"| `calibrate` of a {cal_s:g} s log ≤ {GOAL_CALIBRATE_S:g} s (process "
                 f"CPU; one sample) | {cpu:.1f} s ({wall:.1f} s wall) | — | "
                 f"{_ok(cpu <= GOAL_CALIBRATE_S)} |")
    with tempfile.TemporaryDirectory() as tmp:
        phys_s = 5.0 if args.quick else 35.0
        wall, cpu, fit = calibrate_physical_fit(phys_s, Path(tmp))
    lines += [f"`heli2dof calibrate --params {PHYSICAL}` of a 2-DOF open-loop log ({phys_s:g} s "
              "at 500 Hz, both axes free, 10 V main then 10 V tail, `tools/aero_2dof_csv.py`), "
              f"one sample: {cpu:.1f} s process CPU, {wall:.1f} s wall; fit "
              f"{fit['pitch']:.1f} % pitch, {fit['yaw']:.1f} % yaw.", ""]
    goals.append(f"| physical `calibrate` of a {phys_s:g} s, 500 Hz log ≤ "
                 f"{GOAL_CALIBRATE_PHYSICAL_S:g} s (process CPU; one sample) | {cpu:.1f} s "
                 f"({wall:.1f} s wall) | — | {_ok(cpu <= GOAL_CALIBRATE_PHYSICAL_S)} |")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the report and write it (default docs/benchmarks.md)."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=40, help="rounds of section (a)")
    p.add_argument("--blocks", type=int, default=2, help="blocks for the spread of (a)")
    p.add_argument("--duration", type=float, default=1.0, metavar="S",
                   help="closed-loop sample length of (a), s")
    p.add_argument("--log-repeats", type=int, default=4, help="off/on rounds of (b)")
    p.add_argument("--batch-repeats", type=int, default=4, help="rounds of (c)")
    p.add_argument("--batch-duration", type=float, default=0.2, metavar="S",
                   help="run length of (c), s")
    p.add_argument("--start-repeats", type=int, default=10,
                   help="fresh interpreters per start-up figure of (e)")
    p.add_argument("--sections", default="abcde", help="which sections to run, e.g. 'ab'")
    p.add_argument("--no-calibrate", action="store_true", help="leave out (d)")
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
