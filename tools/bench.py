"""Speed of the twin as ratios that repeat on a shared machine, and the goals they meet.

Every goal is a **paired ratio to a baseline measured in the same run**, from **CPU time**
(a busy neighbour slows the wall clock, not the CPU work of this thread): the case and its
baseline are measured back to back, the ratio is taken **per pair**, and the estimate is the
25 %-trimmed geometric mean of the pair ratios (:func:`pair_ratio`). The machine's speed at
the moment of a pair (a busy neighbour on the other core, the host's other guests, the cache)
is shared by its two samples and cancels in their ratio; a ratio of two separately taken
minima (the estimate this bench used before) keeps it, and the minimum of a sum of short
windows is the luckiest composite of many rounds, not a run. In (a) every case sits between
two baseline samples (A B1 A B2 A ...: a drift linear over the three cancels); the SafeRig
goal's two loops are run next to each other and divided directly. Each ratio's **spread** is
half the width of its 95 % moving-block bootstrap interval over the rounds (blocks of about
n**(1/3) rounds, so that a slow stretch of the run is resampled whole), and its **halves** the
estimate over the first and the second half of the rounds: what two shorter runs would say.
A goal row says **met** when the whole interval is on the goal's side, **not met** when the
whole of it is on the other side, **not decidable** when it straddles the goal. The ratio of
the minima is printed beside each paired ratio.

The exception: the two closed-loop goals of (a) (ANNIBOCC <= 5x bare ``mj_step``) are the
**ratio of the minima** of short windows (:func:`minima_ratio`: every 50 steps timed, each
window's minimum over the rounds, summed; the baseline's minimum over its many samples, one
before and one after every case), with the same bootstrap interval and halves, the paired
ratio beside it. Over eight runs at load 9-18 the paired closed-loop ratio followed the
machine's state (5.28x to 6.14x as the bare step's typical cost went from 3.0 to 4.5 us;
consecutive runs 1-15 % apart), the ratio of minima did not (4.81x to 5.06x; consecutive runs
0.4-3.8 % apart): the contention is intermittent at the scale of a window (0.2-1.3 ms), so
every window meets a quiet moment in 60 rounds, and the minima measure the code on the
quiet machine. A sample of (b) or (c) lasts seconds and never does: there the minima
disagreed by up to 21 % between consecutive runs, the paired ratios by 0.4-11 %. (On the
raw samples below, cut into 40- and 60-round blocks, the minima did disagree by 10-30 %:
blocks of consecutive rounds, in runs that pinned the CPU and froze the GC in some rounds;
the bench's own runs are the evidence for the choice.)

What the ratio cannot cancel: contention does not slow interpreted Python and MuJoCo's C
alike, so the ratio itself moves with the load (the closed loop's pairs in the quietest
quarter of a run at load 6-10: 5.2-5.75x, all its pairs 6.0-6.1x; (a) prints both). Runs at
similar loads agree; to judge a change to a step path under load, count instructions
(``tools/step_instructions.py``).

The calibrations (d) are one sample each (tens of seconds to minutes), and their CPU seconds
follow the machine's speed during them, which moves by 30 % within minutes. Beside the
seconds (the goal's figure) (d) gives a ratio in which such a change cancels: short bare
``mj_step`` samples taken through the calibration (:class:`InterleavedProbe`: before it,
before each of its simulation calls, after it; every 0.1-1.5 s of its CPU), its CPU between
two samples over their mean per-step cost, summed (:func:`bare_equivalents`: its work in
bare ``mj_step``s), over the physics steps it simulated. ``--repeat-check`` runs the bench
twice and prints how far apart the two runs' goal figures are (:func:`repeat_table`; a
calibration's wall seconds, which its goal reads, and its CPU seconds beside them).
The steps it counts are the fit's own and repeat exactly: with the same seed the fit is the
same floats at any load (the physical batch runs on one thread unless asked, since cf13231,
and is bit-equal on two, as are the numba and numpy glues, in
``tests/test_calibration_physical.py``; the fit has no time budget, and string hashing's
seed does not enter it).
``heli2dof calibrate --params quanser-aero`` of the bench's 5 s physical log, seed 0, ``nice
-n 10``, load 8-11 (2026-12-21 07:40-07:50): two processes on main 0cfb8db (hash seeds
random), then two runs in one process on a2e663f (as ``--repeat-check`` runs them,
``PYTHONHASHSEED=12345``): the fitted files byte-identical, the summaries identical but ``wall_s``,
each 228 ``LogSimulator.run`` calls, 1 592 sets, 4 145 000 steps. The count moves with the
code only: the same log and seed at 54f9707, 231 calls, 1 613 sets, 4 222 500 steps, and the
same fitted file byte for byte (d4bcd01 since simulates no set twice); the two runs of a
``--repeat-check --quick --sections d`` at 54f9707 printed the same fit to every digit.

(b) takes 30 pairs and (c) 16 rounds (10 and 8 before): their pairs' ratios scatter by 8-12 %
(sd of the log) and in stretches. Raw samples at load 12.6-13.5 under ``nice -n 10``
(2026-12-21 06:55-07:07): 30 logging pairs, the trimmed ratio of pairs 1-10, 11-20, 21-30
1.349, 1.196, 1.296 (13 % apart; what three runs of the old length would say), of pairs
1-15 and 16-30 1.347 and 1.238 (9 %), of all 30 1.311 (spread +-4.9 %, against +-3.2 to
+-10.8 % for ten); 16 sweep rounds, the first and last 8: 0.503 (+-3.8 %) and 0.532
(+-8.1 %), all 16: 0.518 (+-4.8 %). Where the pairs scatter at random, the interval narrows
as the square root of their number: the previous session's idle +-9.9 % (logging, 10) and
+-4.5 % (sweep, 8) would become about +-5.7 % and +-3.2 % (expected, not yet measured idle).
A pair of (b) costs about 1.3 s of process CPU, a round of (c)'s sweep case about 7 s (it
builds its 1024 rigs' models again; the timed loop and replay are 1.3 s of it). Two
consecutive ``--repeat-check --sections b`` runs of 30 pairs each (load 10.8-11.6,
07:10-07:16): 1.231 and 1.217 (1.1 % apart; intervals +-4-5 %). Since then (b)'s pairs are
taken in parts spread over the bench, beside (a)'s, so that a stretch weighs on a part of
them (by design, as for (a); two whole runs of it not yet measured).

Evidence (2026-12-21, 2 cores shared with 7 other engineers' jobs, the bench under
``nice -n 10``). Raw (a) samples of 2 runs x 120 rounds (bare, ``Twin.step``, the ANNIBOCC
loop on SimRig and through SafeRig, the PID loop, the run-log row, SimRig read+write; load
5.9-9.8), cut into blocks of 40 consecutive rounds (6 blocks, as 6 runs of today's old
length): the largest disagreement between blocks, per row, was 17-30 % for the old estimator
(the ratio of the per-window minima, one bare sample a round), 1.7-6.3 % for the paired
trimmed mean (the paired median 1.9-6.2 %, the paired mean 1.5-7.1 %); blocks of 60 rounds:
old 1.6-27 %, paired 1.3-4.4 %. Two whole runs (120 rounds each), paired: the ANNIBOCC loop
6.08x and 5.99x, through SafeRig 6.61x and 6.53x. Freezing and disabling the GC during the
samples, or pinning the process to one CPU (``os.sched_setaffinity``), interleaved by round in
the same runs, changed neither the levels (within 2 %) nor the blocks' agreement: neither is
used. Bare samples of 500 instead of 2000 steps did as well for the loops; of 200, the
``Twin.step`` ratio's blocks disagreed by 6 % instead of 1.7 %: samples stay at 2000 steps.
Runs of this bench, paired (minima), consecutive two by two: ``--sections a`` (60 rounds in
one part, load 9.5-16.8): the ANNIBOCC loop 5.40x / 5.35x (4.85x / 4.87x), through SafeRig
5.86x / 6.00x (5.25x / 5.32x); ``--sections abc`` (load 9.5-11.6): the loop 5.89x / 5.82x
(4.84x / 4.81x), the SafeRig layer +9.5 / +9.3 %, logging +31.4 / +29.5 % (+26.1 / +53.0 %),
the sweep 44 / 41 % (48 / 39 %); ``--sections abce`` with (a) in parts (load 10.4-13.8):
the loop 5.82x / 6.02x (4.91x / 4.88x), the SafeRig layer +9.3 / +7.7 %, logging +29.5 /
+29.0 %, the sweep 43 / 48 % (39 / 48 %); again (load 11.0-17.8, then 17.8-12.4): the loop
6.14x / 5.28x (5.06x / 4.87x), the SafeRig layer +8.8 / +8.3 %, logging +38.8 / +30.6 % (+46.8
/ +30.4 %), the sweep 42 / 46 % (38 / 46 %). Consecutive runs agree within 3.5 % on the loop,
SafeRig and logging rows in the first three pairs, not in the fourth (the loop 15 %, logging
6 %); the sweep row within 7-11 % (its loop's calling-thread CPU moved
by 19 % between runs: (c) then took 8 rounds); the logging and sweep rows' minima disagreed
by up to 20 %. After this session's changes to the step path (a87deaa, fb681a1, 1e5f3ad), two
consecutive ``--sections a`` runs with the closed-loop goals as minima (load 7.5-7.7): the
loop 4.21x / 4.12x (paired 4.64x / 4.68x), through SafeRig 4.59x / 4.48x (5.05x / 5.11x), the
SafeRig layer +9.1 / +8.8 %. Between
the first and the second pair of runs (10 minutes apart) the paired loop ratio moved from
5.35x to 5.89x (10 %) while the bare ``mj_step`` typical cost went from 3.2 to 4.2 us: the
paired ratio follows the machine's state (above). The ratio of the minima of (a), with 60
rounds and every case between two bare samples (many baseline samples), stayed at
4.81-4.87x in all four: it is the ratio of the luckiest composite of each (the loop's
13.2 us/step against 17-18 us for its typical run), stable where every window met a quiet
moment, and it has no interval.

(a) single rig, CPU time of the measuring thread (``time.thread_time``) per step: bare
    ``mj_step`` of ``models/heli2dof.xml`` (paper preset, gear slack; a fresh ``MjData`` at
    rest, ctrl 0), ``Twin.step``, and the closed loop (:func:`twin.run.loop.run_closed_loop`,
    1 s runs at 1 kHz, the paper reference) on ``SimRig`` and through ``open_rig("sim:")``
    (SimRig behind the SafeRig safety layer), ANNIBOCC's on the compiled path
    (:mod:`twin.run.compiled`, the default where it applies) and, beside it, on the Python
    loop (``compiled=False``), every round running every case once in a
    shuffled order; with a physical preset (``structure = "physical"``), its twin and closed
    loop beside the ideal one;
(b) logging: the 25 s ``heli2dof simulate`` scenario (ANNIBOCC, ``open_rig("sim:")``) without
    and with the rerun recorder, every run with it between two without (A B A), in parts spread
    over the bench as (a)'s rounds are (:class:`LoggingParts`); CPU time of the whole process
    (the recorder's sender thread and rerun's encoders included: every cycle logging adds),
    and the control thread's own CPU time;
(c) 1024 rigs on ``mujoco.batch``, CPU time of the calling thread (``Batch`` runs part of the
    work on it and waits, without spinning, for its other threads: on an idle machine that is
    the wall time): the end-to-end loop of ``heli2dof sweep``
    (:func:`twin.sweep.engine.run_samples`: each rig its own drawn parameters, the envelope,
    clamp and metrics) and :func:`twin.plant.batch.run_batch_closed_loop`, each against
    ``Batch.rollout`` of the controls that loop applied on the same batch (the same physics
    work, one open-loop call), run right after it: each round one pair;
(d) ``heli2dof calibrate`` of a 30 s log at 1 kHz and of a 35 s, 500 Hz 2-DOF log on the
    physical ``quanser-aero``: wall and process CPU time (one sample each; both goals on the
    wall time, the process CPU and the load beside it: each fit's rollouts run on the
    process's cores, so its process CPU counts two threads' real work while the user waits
    the wall time, :func:`_calibrate_row`); each with its CPU per simulated physics step in
    bare ``mj_step``s timed through it.
(e) start-up: ``heli2dof --version`` and ``--help`` in fresh interpreters (CPU of the child,
    the minimum of several).

Usage::

    python tools/bench.py                  # about 5.5 min; prints and writes docs/benchmarks.md
    python tools/bench.py --out docs/x.md  # the same, written elsewhere ('-': stdout only)
    python tools/bench.py --sections ab    # only (a) and (b)
    python tools/bench.py --quick --out -  # a fast smoke run, table to stdout only
    python tools/bench.py --repeat-check   # two runs (about 11 min); how far apart each goal is
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import random
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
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
#: The hidden rig the physical calibrate row's 2-DOF log is written from (tools/aero_2dof_csv.py):
#: unit F's file as published until 2026-12-21, kept as the row's fixed workload.
PHYSICAL_LOG_SOURCE = ROOT / "docs" / "calibration" / "quanser-aero-unitF-equaldrag.toml"


# ---------------------------------------------------------------------- statistics
#: Fraction of the sorted pair ratios dropped at each end before the mean (0.25: the mean of
#: the middle half), taken of their logarithms (a geometric mean: a ratio and its inverse
#: are estimated alike).
TRIM = 0.25
#: Bootstrap resamples for a ratio's interval.
N_BOOT = 2000


@dataclass(frozen=True)
class Ratio:
    """A paired ratio estimate: ``value`` the trimmed geometric mean of the per-round pair
    ratios, ``lo``-``hi`` its 95 % moving-block bootstrap interval over the rounds, ``halves``
    the same estimate over the first and the second half of the rounds (in time: what two
    runs of half the length would say), ``n`` the number of pairs."""

    value: float
    lo: float
    hi: float
    halves: tuple[float, float]
    n: int

    @property
    def spread(self) -> float:
        """Half the interval's width, in percent of the value (NaN for a single pair)."""
        return 100.0 * (self.hi - self.lo) / (2.0 * self.value) if self.n > 1 else math.nan

    def scaled(self, factor: float) -> Ratio:
        """The same estimate times ``factor`` (a unit or a per-substep conversion)."""
        return Ratio(self.value * factor, self.lo * factor, self.hi * factor,
                     (self.halves[0] * factor, self.halves[1] * factor), self.n)


def trimmed_log_mean(x: np.ndarray, trim: float = TRIM, axis: int = -1) -> np.ndarray:
    """exp of the ``trim``-trimmed mean of log(x) along ``axis`` (a robust geometric mean:
    a few pairs hit by an interrupt or a burst of contention fall outside the kept middle)."""
    lx = np.sort(np.log(np.asarray(x, dtype=float)), axis=axis)
    n = lx.shape[axis]
    c = min(int(n * trim), (n - 1) // 2)
    kept = np.take(lx, np.arange(c, n - c), axis=axis)
    return np.exp(kept.mean(axis=axis))


def pair_ratio(num: Sequence[float], den: Sequence[float], *, seed: int = 0,
               block: int | None = None) -> Ratio:
    """The paired estimate of cost(num) / cost(den) from per-round costs measured back to
    back (``num[i]`` and ``den[i]`` the same round): the ratio per pair, then
    :func:`trimmed_log_mean` of the pair ratios. Noise the two share (the machine's speed
    during the pair: a busy neighbour, the host, the cache) cancels in each ratio; a ratio of
    separately taken minima keeps it.

    Its interval is a moving-block bootstrap over the rounds (blocks of ``block`` rounds,
    default about n**(1/3), so that a slow stretch of the run is resampled whole).

    Raises
    ------
    ValueError
        If the sequences differ in length, are empty, or hold a cost that is not a finite
        positive number.
    """
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"pair_ratio needs two equal, non-empty 1-D sequences; got {a.shape} "
                         f"and {b.shape}")
    if not (np.all(np.isfinite(a) & (a > 0)) and np.all(np.isfinite(b) & (b > 0))):
        raise ValueError("pair_ratio: every cost must be a finite positive number")
    r = a / b
    n = r.size
    value = float(trimmed_log_mean(r))
    if n == 1:
        return Ratio(value, value, value, (value, value), 1)
    h = n // 2
    halves = (float(trimmed_log_mean(r[:h])), float(trimmed_log_mean(r[h:])))
    length = max(1, min(n, block or round(n ** (1 / 3))))
    k = -(-n // length)
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n - length + 1, size=(N_BOOT, k))
    idx = (starts[:, :, None] + np.arange(length)).reshape(N_BOOT, -1)[:, :n]
    boot = trimmed_log_mean(r[idx], axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return Ratio(value, float(min(lo, value)), float(max(hi, value)), halves, n)


def goal_status(r: Ratio, goal: float, *, at_most: bool = True) -> str:
    """``met`` when the whole interval of ``r`` is on the goal's side (``<= goal`` when
    ``at_most``, else ``>= goal``), ``**not met**`` when the whole of it is on the other side,
    ``not decidable`` when it straddles the goal (a single pair: its value decides)."""
    lo, hi = (r.lo, r.hi) if r.n > 1 else (r.value, r.value)
    if not at_most:
        lo, hi, goal = -hi, -lo, -goal
    if hi <= goal:
        return "met"
    if lo > goal:
        return "**not met**"
    return "not decidable"


def minima_ratio(num: np.ndarray, den: np.ndarray, *, seed: int = 0,
                 block: int | None = None) -> Ratio:
    """The ratio of minima of short windows, as a :class:`Ratio`: ``num`` and ``den`` hold,
    per round (rows), each window's CPU time (columns; a round's several samples already
    reduced to their per-window minimum); the estimate is the sum over windows of each
    window's minimum over the rounds, per window, of ``num`` over that of ``den``. Its
    interval is a moving-block bootstrap over the rounds (as :func:`pair_ratio`'s; a
    resample holds fewer distinct rounds, so the interval leans above the value), its halves
    the estimate over the first and the second half of the rounds.

    Raises
    ------
    ValueError
        If the two do not hold the same number of rounds, or a window time is not finite
        and positive.
    """
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[0] != b.shape[0] or a.shape[0] == 0:
        raise ValueError(f"minima_ratio needs two (rounds, windows) arrays with the same "
                         f"rounds; got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a) & (a > 0)) and np.all(np.isfinite(b) & (b > 0))):
        raise ValueError("minima_ratio: every window time must be a finite positive number")

    def est(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return x.min(axis=-2).mean(axis=-1) / y.min(axis=-2).mean(axis=-1)

    n = a.shape[0]
    value = float(est(a, b))
    if n == 1:
        return Ratio(value, value, value, (value, value), 1)
    h = n // 2
    halves = (float(est(a[:h], b[:h])), float(est(a[h:], b[h:])))
    length = max(1, min(n, block or round(n ** (1 / 3))))
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n - length + 1, size=(N_BOOT // 2, -(-n // length)))
    idx = (starts[:, :, None] + np.arange(length)).reshape(N_BOOT // 2, -1)[:, :n]
    lo, hi = np.percentile(est(a[idx], b[idx]), [2.5, 97.5])
    return Ratio(value, float(min(lo, value)), float(max(hi, value)), halves, n)


def _fmt_ratio(r: Ratio, fmt: Callable[[float], str]) -> str:
    """``±s % [lo, hi]; halves a, b`` for the goal table."""
    if r.n == 1:
        return "— (one pair)"
    return (f"±{r.spread:.1f} % [{fmt(r.lo)}, {fmt(r.hi)}]; halves {fmt(r.halves[0])}, "
            f"{fmt(r.halves[1])}")


def ratio_of_mins(num: Sequence[float], den: Sequence[float]) -> float:
    """min(num) / min(den): the estimate the bench used before the paired one (kept beside
    it for comparison)."""
    return float(min(num) / min(den))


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
        self.due, self.at = WINDOW - 1, -1   # the next window's last step, the last tick's

    def update(self, k: int) -> None:
        # The Python loop calls it every step: a tick at each window's last step. The
        # compiled path calls it once per chunk (about 100 steps) with the chunk's last
        # step: each window the call ends gets its tick by steps, on the line from the last
        # tick to now (a chunk's steps cost alike); the windows still sum to the run.
        if k >= self.due:
            now = time.thread_time()
            t0, k0 = self.ticks[-1], self.at
            while k >= self.due:
                self.ticks.append(t0 + (now - t0) * ((self.due - k0) / (k - k0)))
                self.at = self.due
                self.due += WINDOW

    def finish(self, result: object) -> None:
        """Nothing to close."""


class Loop:
    """CPU seconds of every WINDOW steps of :func:`run_closed_loop` (the rig and controller
    are made once; every round re-opens the rig and resets the controller, as a new run
    does, so every round repeats the same trajectory)."""

    def __init__(self, controller: str, duration: float, *, preset: str = "paper",
                 safe: bool = False, compiled: bool = True, **gains: object) -> None:
        plant = PRESETS[preset]
        self.compiled = compiled   # run_closed_loop's compiled path where it applies
        self.ctl = make_controller(controller, plant.model(), plant.control_period, **gains)
        self.rig = open_rig("sim:", params=plant) if safe else SimRig(plant)
        self.ref = make_reference("paper")
        self.duration = duration
        self.name = controller

    def __call__(self) -> np.ndarray:
        clock = _WindowClock()
        res = run_closed_loop(self.ctl, self.rig, self.ref, self.duration, sink=clock,
                              compiled=self.compiled)
        if res.stopped_early:
            raise RuntimeError(f"{self.name}: benchmark run stopped early: {res.stop_reason}")
        return np.diff(clock.ticks)


@dataclass
class Rounds:
    """Section (a)'s samples: per case, every round's per-window CPU times; per case other
    than the baseline, the baseline's samples just before and just after it."""

    base: str
    samples: dict[str, list[np.ndarray]]
    before: dict[str, list[np.ndarray]]
    after: dict[str, list[np.ndarray]]

    @staticmethod
    def per_step(sample: np.ndarray) -> float:
        """CPU seconds per step of one sample (its windows summed)."""
        return float(sample.sum() / (sample.size * WINDOW))

    def cost(self, key: str) -> np.ndarray:
        """Per-step CPU seconds of every round's sample of ``key``."""
        return np.array([self.per_step(a) for a in self.samples[key]])

    def base_cost(self, key: str) -> np.ndarray:
        """Per round, the baseline's per-step cost around ``key``'s sample: the mean of the
        sample before and the sample after (a drift linear over the three cancels)."""
        return np.array([0.5 * (self.per_step(b) + self.per_step(c))
                         for b, c in zip(self.before[key], self.after[key], strict=True)])

    def vs_base(self, key: str) -> Ratio:
        """``key`` over the baseline, paired by round (:func:`pair_ratio`)."""
        return pair_ratio(self.cost(key), self.base_cost(key))

    def vs(self, key: str, other: str, *, direct: bool = False) -> Ratio:
        """``key`` over ``other``, paired by round: each over its own baseline pair, one ratio
        over the other (the machine's speed at each sample's moment cancels in each); with
        ``direct``, the two costs' own ratio (for two cases run next to each other,
        ``paired_rounds(adjacent=...)``: the baselines' noise left out)."""
        if direct:
            return pair_ratio(self.cost(key), self.cost(other))
        return pair_ratio(self.cost(key) / self.base_cost(key),
                          self.cost(other) / self.base_cost(other))

    def vs_base_quiet(self, key: str, quantile: float = 0.25) -> Ratio:
        """:meth:`vs_base` of the pairs whose baseline was among the fastest ``quantile`` of
        them (the machine's quietest moments of the run): beside :meth:`vs_base`, how much
        the ratio itself moves with the contention, which pairing does not cancel."""
        base = self.base_cost(key)
        keep = base <= np.quantile(base, quantile)
        return pair_ratio(self.cost(key)[keep], base[keep])

    def typical(self, key: str) -> float:
        """The typical per-step cost of ``key`` in this run (s): the trimmed geometric mean
        of its rounds' costs (the machine's speed during the run included)."""
        return float(trimmed_log_mean(self.cost(key)))

    def round_minima(self, key: str) -> np.ndarray:
        """(rounds, windows): each round's per-window CPU times of ``key`` (the baseline's
        several samples a round reduced to their per-window minimum)."""
        a = np.asarray(self.samples[key])
        if key != self.base:
            return a
        per_round = len(self.samples)  # the baseline once, then once after every other case
        return a.reshape(-1, per_round, a.shape[-1]).min(axis=1)

    def vs_base_minima(self, key: str) -> Ratio:
        """``key`` over the baseline as :func:`minima_ratio` (with its interval)."""
        return minima_ratio(self.round_minima(key), self.round_minima(self.base))

    def min_ratio(self, key: str, other: str | None = None) -> float:
        """The estimate this bench used before the paired one: the ratio of
        :func:`per_unit_min` of the two (``other`` default the baseline)."""
        return per_unit_min(self.samples[key]) / per_unit_min(self.samples[other or self.base])


def paired_rounds(cases: dict[str, Callable[[], np.ndarray]], base: str, rounds: int,
                  seed: int = 0, adjacent: Sequence[tuple[str, str]] = ()) -> Rounds:
    """Every round: the baseline ``base``, then every other case in an order shuffled per
    round, each followed by the baseline again (A B1 A B2 A ...: every case between two
    baseline samples, each baseline sample shared by its two neighbours). The two cases of
    each ``adjacent`` pair always follow each other (with one baseline sample between them),
    in an order alternating per round, for a direct ratio of the two (:meth:`Rounds.vs`)."""
    paired = {k for pair in adjacent for k in pair}
    units: list[tuple[str, ...]] = [(k,) for k in cases if k != base and k not in paired]
    units += [tuple(pair) for pair in adjacent]
    out = Rounds(base, {k: [] for k in cases}, {k: [] for k in cases if k != base},
                 {k: [] for k in cases if k != base})
    rng = random.Random(seed)
    for i in range(rounds):
        rng.shuffle(units)
        prev = cases[base]()
        out.samples[base].append(prev)
        for unit in units:
            for key in (unit if i % 2 == 0 else unit[::-1]):
                sample = cases[key]()
                nxt = cases[base]()
                out.samples[key].append(sample)
                out.samples[base].append(nxt)
                out.before[key].append(prev)
                out.after[key].append(nxt)
                prev = nxt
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
    """Scenario runs off, on, off, on, ..., off: ``rounds`` runs with the recorder, each
    between two without it (``rounds + 1`` of those; A B A, as in (a)). ``on:*[i]`` pairs
    with the mean of ``off:*[i]`` and ``off:*[i + 1]`` (:func:`logging_pairs`)."""
    keys = ("proc", "thread", "wall")
    out: dict[str, list[float]] = {f"{side}:{k}": [] for side in ("off", "on") for k in keys}
    with tempfile.TemporaryDirectory() as tmp:
        scenario_run(0.2, None)
        scenario_run(0.2, Path(tmp) / "warmup.rrd")
        size = 0
        for i in range(2 * rounds + 1):
            side = "on" if i % 2 else "off"
            rrd = Path(tmp) / f"r{i}.rrd" if side == "on" else None
            for k, v in zip(keys, scenario_run(duration, rrd), strict=True):
                out[f"{side}:{k}"].append(v)
            if rrd is not None:
                size = rrd.stat().st_size
                rrd.unlink()
    out["rrd_bytes"] = [float(size)]
    return out


class LoggingParts:
    """Section (b)'s runs, taken in ``chunks`` parts spread over the bench (before, between
    and after the other sections, each beside a part of (a)'s rounds), each part off on off
    ... off (:func:`logging_rounds`): the pair ratios move in stretches of several pairs,
    which then weigh on a part of them, not on all."""

    def __init__(self, args: argparse.Namespace, chunks: int) -> None:
        from twin.run.scenario import PAPER_DURATION_S

        self.duration = 1.0 if args.quick else PAPER_DURATION_S
        self.rounds = 1 if args.quick else max(1, args.log_repeats)
        self.chunks = max(1, min(chunks, self.rounds))
        self.parts: list[dict[str, list[float]]] = []

    def collect(self, i: int) -> None:
        """Take part ``i`` of the runs (none past the last part)."""
        sizes = chunk_sizes(self.rounds, self.chunks)
        if i < len(sizes):
            self.parts.append(logging_rounds(self.duration, sizes[i]))

    def pairs(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(on, off) of every part's pairs (:func:`logging_pairs`: each run with the recorder
        and the mean of the two without it around it in its part), in the order taken."""
        ps = [logging_pairs(lg, key) for lg in self.parts]
        return np.concatenate([on for on, _ in ps]), np.concatenate([off for _, off in ps])

    def runs(self, side: str, key: str) -> np.ndarray:
        """Every part's runs of ``side`` (``on``, ``off``) for ``key``."""
        return np.concatenate([lg[f"{side}:{key}"] for lg in self.parts])


def logging_pairs(lg: dict[str, list[float]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(on, off) per pair for ``key`` (``proc``, ``thread``, ``wall``) of
    :func:`logging_rounds`: each run with the recorder, and the mean of the two without it
    around it."""
    on, off = np.asarray(lg[f"on:{key}"]), np.asarray(lg[f"off:{key}"])
    return on, 0.5 * (off[:-1] + off[1:])


# ---------------------------------------------------------------------- batch
def _cpu() -> np.ndarray:
    """(calling-thread CPU, process CPU) now, s: (c) keeps both (the process's counts the
    batch engine's other threads too: the work, whichever thread did it)."""
    return np.array([time.thread_time(), time.process_time()])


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
            self.cpu, self.wall = np.zeros(2), 0.0
            self.initial: np.ndarray | None = None
            super().__init__(*a, **k)
            TimedBatch.last = self
            TimedBatch.made.append(self)

        def reset(self, *a: object, **k: object) -> None:
            super().reset(*a, **k)
            self.initial = self.state.copy()
            self.controls.clear()

        def __enter__(self) -> TimedBatch:
            self._t = (_cpu(), time.perf_counter())
            return self

        def __exit__(self, *exc: object) -> None:
            self.cpu = _cpu() - self._t[0]
            self.wall = time.perf_counter() - self._t[1]
            super().__exit__(*exc)

        def _step_batch(self, ids: np.ndarray | None) -> np.ndarray | None:
            if TimedBatch.capture:
                self.controls.append(np.array(self._ctrl))
            return super()._step_batch(ids)

        def replay(self) -> np.ndarray:
            """CPU (:func:`_cpu`) of one ``Batch.rollout`` of the kept controls from the
            run's initial states, on this batch (the same per-rig models)."""
            ctrl = np.ascontiguousarray(np.stack(self.controls, axis=1))
            super().reset(self.initial)
            b = self._batch
            t0 = _cpu()
            b.rollout(ctrl.shape[1], control=ctrl, record=())
            return _cpu() - t0

    return TimedBatch


def sweep_loop_case(n_rigs: int, duration: float, batch_size: int | None = None
                    ) -> Callable[[bool], tuple[np.ndarray, np.ndarray, int]]:
    """One sample of what ``heli2dof sweep -n N`` runs on the local backend: each batch of
    ``spec.batches()`` through :func:`twin.sweep.engine.run_batch` (ANNIBOCC, ±20 % drawn
    rigs; ``batch_size`` None: the command's default): (loop CPU s, replay CPU s (each
    :func:`_cpu`), rig-steps),
    summed over the batches. The loop is each batch's stepping loop (the rigs' models are
    built before it, as every sweep builds them)."""
    from twin.sweep import engine
    from twin.sweep.sampling import SweepSpec

    kw = {} if batch_size is None else {"batch_size": batch_size}
    spec = SweepSpec(controller="annibocc", n=n_rigs, duration=duration, **kw)
    timed = _timed_batch_class()

    def sample(capture: bool) -> tuple[np.ndarray, np.ndarray, int]:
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
        sample.made = made  # type: ignore[attr-defined]
        steps = round(duration / spec.nominal().control_period) * n_rigs
        cpu = sum((bt.cpu for bt in made), np.zeros(2))
        replay = sum((bt.replay() for bt in made), np.zeros(2)) if capture else np.full(2, np.nan)
        return cpu, replay, steps

    sample.batch_size = spec.batch_size  # type: ignore[attr-defined]
    return sample


def step_only_case(sweep: Callable[[bool], tuple[np.ndarray, np.ndarray, int]]
                   ) -> Callable[[bool], tuple[np.ndarray, np.ndarray, int]]:
    """The bound of the sweep row: the controls of one sample of ``sweep`` (a
    :func:`sweep_loop_case` of one batch) applied again on its batch by ``Batch.step`` alone,
    one call a control step with only the copy of that step's controls around it (no law,
    no envelope, no metrics, no Python of :meth:`BatchTwin.step`); (loop CPU, replay CPU,
    rig-steps) as the other cases. Its loop / physics rate is the most a loop that calls
    ``Batch.step`` once a control step can reach."""
    sweep(True)
    made = sweep.made  # type: ignore[attr-defined]
    if len(made) != 1:
        raise ValueError("the step-only bound takes a sweep of one batch")
    bt = made[0]
    controls = [np.array(c) for c in bt.controls]
    initial = bt.initial.copy()
    steps = len(controls) * bt.n_rigs   # the sweep's own batch: its models, its threads

    def sample(capture: bool) -> tuple[np.ndarray, np.ndarray, int]:
        bt.reset(initial)
        b, ctrl = bt._batch, bt._ctrl
        t0 = _cpu()
        for c in controls:
            ctrl[...] = c
            b.step()
        cpu = _cpu() - t0
        bt.controls[:] = controls
        return cpu, (bt.replay() if capture else np.full(2, np.nan)), steps

    return sample


def batch_loop_case(n_rigs: int, duration: float
                    ) -> Callable[[bool], tuple[np.ndarray, np.ndarray, int]]:
    """One sample of :func:`run_batch_closed_loop` (BatchANNIBOCC, paper rigs)."""
    from controllers import controller_entry
    from twin.plant.batch import run_batch_closed_loop

    plant = PRESETS["paper"]
    timed = _timed_batch_class()
    ctl = controller_entry("annibocc").build_batch(plant.model(), plant.control_period, n_rigs)
    bt = timed(plant, n_rigs)
    ref = make_reference("paper")
    run_batch_closed_loop(ctl, bt, ref, 0.02, record=False)

    def sample(capture: bool) -> tuple[np.ndarray, np.ndarray, int]:
        timed.capture = capture
        try:
            bt.reset()
            t0 = _cpu()
            run_batch_closed_loop(ctl, bt, ref, duration, record=False)
            cpu = _cpu() - t0
        finally:
            timed.capture = False
        steps = round(duration / plant.control_period) * n_rigs
        return cpu, (bt.replay() if capture else np.full(2, np.nan)), steps

    return sample


def batch_rounds(case: Callable[[bool], tuple[np.ndarray, np.ndarray, int]], rounds: int
                 ) -> dict[str, list[float]]:
    """Loop and replay CPU per rig-step, each round one loop (its controls kept) and the
    replay of them right after: calling-thread CPU (``loop``, ``physics``) and process CPU
    (``loop:proc``, ``physics:proc``)."""
    out: dict[str, list[float]] = {"loop": [], "physics": [], "loop:proc": [],
                                   "physics:proc": []}
    for _ in range(rounds):
        cpu, replay, steps = case(True)
        for suffix, i in (("", 0), (":proc", 1)):
            out[f"loop{suffix}"].append(float(cpu[i]) / steps)
            out[f"physics{suffix}"].append(float(replay[i]) / steps)
    return out


# ---------------------------------------------------------------------- calibrate
#: Bare ``mj_step``s in each probe sample of (d) (about 2 ms; a fit's simulation call of a
#: 30 s log lasts 0.1-1 s of CPU, so the probes cost under 1 % of the calibration's CPU).
PROBE_STEPS = 500


def bare_equivalents(costs: Sequence[float], spans: Sequence[float]) -> float:
    """Work in bare ``mj_step`` calls: each span's CPU (s) over the mean per-step cost (s)
    of the two probe samples around it (``costs[i]`` just before ``spans[i]``,
    ``costs[i + 1]`` just after it), summed. A calibration's CPU so divided by the machine's
    speed measured through it does not follow that speed, as its CPU seconds do (a drift
    linear over a span cancels, as in (a)'s A B A).

    Raises
    ------
    ValueError
        If there is not exactly one cost more than spans, no span, a cost that is not a
        finite positive number, or a span that is not finite and >= 0.
    """
    c, w = np.asarray(costs, dtype=float), np.asarray(spans, dtype=float)
    if c.ndim != 1 or w.ndim != 1 or w.size == 0 or c.size != w.size + 1:
        raise ValueError(f"bare_equivalents needs n + 1 probe costs around n >= 1 spans; got "
                         f"{c.size} and {w.size}")
    if not (np.all(np.isfinite(c) & (c > 0)) and np.all(np.isfinite(w) & (w >= 0))):
        raise ValueError("bare_equivalents: every cost must be finite and positive, every "
                         "span finite and >= 0")
    return float(np.sum(w / (0.5 * (c[:-1] + c[1:]))))


class InterleavedProbe:
    """Bare ``mj_step`` samples of the paper model (:data:`PROBE_STEPS` steps each, CPU of
    the thread) taken before a calibration, before each of its simulation calls
    (``LogSimulator.run``: the rollout's threads idle) and after it: the machine's speed
    through the calibration. ``costs``: each sample's per-step CPU (s); ``spans``: the
    process CPU between consecutive samples (s, every thread: the calibration's, the samples
    left out); ``set_steps``: the physics steps the calls simulated (parameter sets times the
    log's steps, the gear slack's first pass not counted)."""

    def __init__(self, steps: int = PROBE_STEPS) -> None:
        self.bare = BareStep("paper", steps)
        self.costs: list[float] = []
        self.spans: list[float] = []
        self.set_steps = 0
        self.sample_wall = 0.0          # wall time of the samples inside the block, s
        self._end: float | None = None  # process CPU at the end of the last sample

    def take(self, inside: bool = False) -> None:
        """One sample (``inside``: within the timed block, whose wall time it is in)."""
        w0, start = time.perf_counter(), time.process_time()
        if self._end is not None:
            self.spans.append(start - self._end)
        self.costs.append(Rounds.per_step(self.bare()))
        self._end = time.process_time()
        if inside:
            self.sample_wall += time.perf_counter() - w0

    @contextlib.contextmanager
    def around(self) -> Iterator[InterleavedProbe]:
        """A sample before the block, before every ``LogSimulator.run`` call in it (the
        method patched for the block only) and after it."""
        from twin.calibration import simulate

        real = simulate.LogSimulator.run
        probe = self

        def run(sim: simulate.LogSimulator, params: Sequence[object]) -> np.ndarray:
            probe.take(inside=True)
            out = real(sim, params)
            nsub = sim.params_for(params[0]).physics_substeps
            probe.set_steps += len(params) * (sim.log.n - 1) * nsub
            return out

        self.take()
        simulate.LogSimulator.run = run  # type: ignore[method-assign]
        try:
            yield self
        finally:
            simulate.LogSimulator.run = real  # type: ignore[method-assign]
        self.take()

    @property
    def cpu(self) -> float:
        """Process CPU of the block, the samples inside it left out (s)."""
        return float(sum(self.spans))

    def work(self) -> float:
        """The block's CPU in bare ``mj_step`` calls (:func:`bare_equivalents`)."""
        return bare_equivalents(self.costs, self.spans)

    def per_step(self) -> float:
        """The block's CPU per simulated physics step, in bare ``mj_step`` calls."""
        return self.work() / max(1, self.set_steps)


def _timed_calibrate(argv: list[str], probe: InterleavedProbe | None) -> tuple[float, float]:
    """Wall and process CPU (s) of ``heli2dof ARGV`` in this process; with ``probe``, the
    probe's samples taken through it (:meth:`InterleavedProbe.around`) and left out."""
    from twin.cli.main import main as heli2dof

    with probe.around() if probe is not None else contextlib.nullcontext():
        p0, t0 = time.process_time(), time.perf_counter()
        heli2dof(argv)
        wall, cpu = time.perf_counter() - t0, time.process_time() - p0
    if probe is None:
        return wall, cpu
    return wall - probe.sample_wall, probe.cpu


def calibrate_fit(seconds: float, tmp: Path, probe: InterleavedProbe | None = None
                  ) -> tuple[float, float, float]:
    """Wall and process CPU time of ``heli2dof calibrate`` on an AERO-style pitch step of
    ``seconds`` at 1 kHz (``tools/aero_step_csv.py``), and the fit percent it reached
    (``probe``: :func:`_timed_calibrate`)."""
    import json
    import subprocess

    csv = tmp / "aero.csv"
    subprocess.run([sys.executable, str(ROOT / "tools" / "aero_step_csv.py"), str(csv),
                    "--duration", str(seconds)], check=True, capture_output=True)
    summary = tmp / "calibrate.json"
    wall, cpu = _timed_calibrate(
        ["calibrate", str(csv), "--params", "paper", "--lock", "yaw", "--columns",
         "time=time,Vp=pitch_voltage,theta=pitch_angle", "--out", str(tmp / "fit.toml"),
         "--summary", str(summary), "--quiet"], probe)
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


def _startup_section(args: argparse.Namespace, lines: list[str], goals: Goals) -> None:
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
    goals.figure(f"`heli2dof --version`{SECONDS}", v_cpu)
    goals.figure(f"`heli2dof --help`{SECONDS}", h_cpu)


def calibrate_physical_fit(seconds: float, tmp: Path, probe: InterleavedProbe | None = None
                           ) -> tuple[float, float, dict]:
    """Wall and process CPU time of ``heli2dof calibrate --params quanser-aero`` on a 2-DOF
    open-loop log of ``seconds`` at 500 Hz, both axes free (``tools/aero_2dof_csv.py``: 10 V
    main, then 10 V tail), and the fit percent per axis (``probe``: :func:`_timed_calibrate`).
    The log is written from a fixed file, ``PHYSICAL_LOG_SOURCE`` (the unit-F file the goal
    was first measured on), not from whichever file is published: the row must time the
    same work in every session."""
    import json
    import subprocess

    csv = tmp / "aero2dof.csv"
    subprocess.run([sys.executable, str(ROOT / "tools" / "aero_2dof_csv.py"), str(csv),
                    "--duration", str(seconds), "--params", str(PHYSICAL_LOG_SOURCE)],
                   check=True, capture_output=True)
    summary = tmp / "calibrate_physical.json"
    wall, cpu = _timed_calibrate(
        ["calibrate", str(csv), "--params", PHYSICAL, "--columns",
         "time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle",
         "--out", str(tmp / "fit_physical.toml"), "--summary", str(summary), "--quiet"], probe)
    return wall, cpu, json.loads(summary.read_text())["fit_percent"]


# ---------------------------------------------------------------------- report
NOTES = [
    "## Notes", "",
    "- Method. On a shared 2-core machine (load average 10-20 while 8 engineers work) the wall "
    "time of a run moves by 2-4x between runs, and even the CPU time of the measuring thread "
    "by 30 % or more (cache and host contention inflate it). Each ratio is therefore paired: "
    "the case and its baseline back to back, the ratio per pair, then the trimmed geometric "
    "mean of the pair ratios, so that the machine's speed of the moment cancels in each pair. "
    "The ratio of the minima (each case's per-window minima over the rounds, summed) is "
    "printed beside it. The closed-loop goals of (a) are the ratio of the minima instead: "
    "over eight runs at load 9-18 the paired closed-loop ratio followed the machine's state "
    "(5.28-6.14x), the minima did not (4.81-5.06x), while for (b) and (c), whose samples "
    "last seconds, the minima disagreed by up to 21 % between consecutive runs and the "
    "paired ratios by at most 11 % (the docstring of `tools/bench.py` gives the evidence).",
    "- Load. The paired ratios repeat between consecutive runs at similar loads, but the ratio "
    "itself moves with the contention: it does not slow interpreted Python and MuJoCo's C "
    "alike (the ANNIBOCC loop's pairs in the quietest quarter of one run at load 6-10: "
    "5.2-5.75x, all its pairs 6.0-6.1x; (a) prints both for every run). Compare runs at "
    "similar loads; to judge a change to a step path under load, count instructions instead "
    "(`python tools/step_instructions.py`, callgrind: the same on any load), before and after "
    "on the same part.",
    "- SafeRig (a). The layer's own cost per closed-loop step, in instructions (`python "
    "tools/step_instructions.py loop safe_loop`, callgrind: the same on any load): 14 628 "
    "on main ae8cd43 (93 044 and 107 672, +15.7 %), 10 785 after the one envelope test "
    "(+11.6 %; `sim`/`safe`: 14 780 -> 10 715). What it still does per step: two Python "
    "frames and `Envelope.violation`'s, two `tolist`s, the copy of the command (the layer's "
    "own array: a backend may keep it), the three flags in the backend's dict, four chained "
    "float comparisons each for the envelope and the limits (bounds clipped to the finite "
    "floats, so they refuse NaN and inf too) and one for the watchdog's deadline. "
    "`StateSample` is a slotted dataclass since a87deaa: its attribute loads (about 13 a "
    "step) cost about 30 instructions each, not the 290 of the split `__dict__` on which "
    "CPython 3.11's specialised load deoptimised. In `tools/bench.py "
    "--sections a` (40 rounds), before and after interleaved at load 18-45 (2026-12-21 "
    "01:12-01:14): +11.6 %, +11.7 % on ae8cd43; +7.1 %, +7.9 % after (spreads 0.6-1.0 %).",
    "- The closed-loop figures include the bench's own window clock (a sink called every step "
    "of the Python loop, about 0.1 µs; once per chunk on the compiled path, whose windows "
    "share a chunk's time by steps). A Python-loop step is `Twin.step` (`mj_step`, in contact "
    "with the gear slack more often than the bare step at rest, plus the gear copy and the "
    "checks), the law's call, the reference sample, the rig's sample and the run log's row: "
    "each a few Python objects and small arrays. A compiled-path step (`twin/run/compiled.py`) "
    "is the same work in one numba call per chunk, less the Python, plus the reference "
    "tabulated in Python and one Python-loop step per chunk.",
    "- Logging (b): the recorder writes every stored SI series into one entity, `/run` (44 "
    "values a step, in the run log's column order: since 2e12cca), the viewer's degree "
    "copies in `/display` every 10th step (layout `/4`, `docs/recording.md`), the 3D rig "
    "every 10th step, the final blueprint with legends placed on the whole run (the 25 s "
    "run ends within `FIRST_BLUEPRINT_S`, so it sends no first one) and the summary. The "
    "process figure counts every thread (the recorder's sender and rerun's encoders); on "
    "an idle 2-core machine part of it overlaps the control thread, whose own figure is "
    "the lower bound. The recorder's own work, counted (callgrind, a warm recording of the "
    "25 s run log in two sends of 12 500 rows, rerun's threads included; "
    "`docs/recording.md`, \"One data entity\"): 611.4 M instructions on 61967af, 473.8 M "
    "on 77585c6, of which about 234 M is rerun's LZ4 compression of the 44 float64 values "
    "a step (rerun 0.41's file sink always compresses: the floor of this layout). Timed "
    "against 61967af, trees alternated (load 6.7-10): +32.1 / +37.4 % there, +27.6 / "
    "+29.8 % after.",
    "- Batch (c): the goal's baseline is MuJoCo's batch engine on the same batch (the same "
    "per-rig models) replaying the controls the loop applied, in one `rollout` call; the loop "
    "adds the law's arithmetic over 1024 rigs, one `Batch.step` call per control step with the "
    "gear copy, and the sweep's envelope, clamp and metrics. The loop is what `heli2dof sweep` "
    "runs per batch (its rigs' models are built before it, and are not in the figure). Of the "
    "loop, ANNIBOCC's batched kernel (150 RBF nodes per rig) cost about as much per rig-step "
    "on one thread as the calling thread's share of the physics, which bounded this ratio "
    "near 1/2; the sweep now runs it on its batch's threads (`BatchANNIBOCC(nthread=)`, "
    "a2687a1: the calling thread's share of the law 1.8-1.9 -> 1.0-1.1 us per rig-step, the "
    "process CPU unchanged), so the process-CPU ratio printed beside it is the one that "
    "counts every thread of both. The `run_batch_closed_loop` row builds its law on one "
    "thread.",
    "- Calibration (d). Both goals are in seconds of wall time, the process CPU beside it "
    "(below); the process CPU follows the machine's speed (two idle runs of the previous "
    "bench: 54.0 and 44.6 s, 19 % apart, for the same work in bare `mj_step`s, 12.6 and "
    "12.7 M). Beside it, the CPU per simulated physics step"
    " in bare `mj_step`s timed through the calibration (the docstring's `InterleavedProbe`) "
    "cancels such a change of speed; where the speed holds, it adds the probes' own noise. At"
    " load 11-13 under `nice -n 10` (2026-12-21 06:20-07:28): three consecutive 30 s paper "
    "calibrations took 41.9, 39.0, 42.1 s CPU (8.0 % apart) and 2.15, 2.06, 2.08x (4.3 %), "
    "where the former figure (CPU over one probe before and one after) was 9.5, 10.4, 11.1 M "
    "bare `mj_step`s (16 %); two physical calibrations of a 12 s log: 63.8, 66.4 s (4.1 %), "
    "2.63, 2.54x (3.8 %), the former 20.0, 18.3 M (9.2 %; its Python-stepped batch slowed "
    "less than the bare step: median probe 2.90, then 3.55 µs); `--repeat-check --quick "
    "--sections d` (5 s logs): 12.47, 12.81 s (2.7 %) and 2.36, 2.21x (6.8 %); physical "
    "43.66, 43.46 s (0.5 %) and 3.02, 2.96x (2.3 %). Every one within 10 %, in seconds and as"
    " the ratio, at a steady load; the ratio is the one to quote where the two runs' loads "
    "differ. Taking the minimum of two calibrations instead would double (d), about 2.5 min "
    "on an idle machine. `python tools/bench.py --repeat-check` runs the bench twice and "
    "tabulates how far apart each goal figure is. The work itself repeats exactly (same seed,"
    " same fit, same steps): four physical calibrations of the 5 s log (seed 0, `nice -n 10`,"
    " load 8-11, main 0cfb8db and a2e663f; two processes, then two runs in one process as "
    "`--repeat-check` does, another `PYTHONHASHSEED`) wrote byte-identical fitted files and "
    "summaries (all but `wall_s`) from 228 simulation calls, 1 592 parameter sets, "
    "4 145 000 steps each. The physical row's goal is its **wall** time: since 14590eb its "
    "log's rollouts run on the cores the process may use (`HELI2DOF_FIT_THREADS`), so its "
    "process CPU counts two threads' work while the user waits the wall time; a wall time is "
    "a figure only on an otherwise idle machine, so the row prints the load beside it. The "
    "30 s row's goal is its wall time too (since 2026-12-21 15:40 UTC; process CPU before): "
    "its fit's `mujoco.rollout` calls run on `os.cpu_count()` threads, and those threads do "
    "the work rather than wait for it (the same fit at load 9-10: 49.7 s process CPU on two "
    "threads, 59.3 s on one; the docstring of `_calibrate_row`), so its process CPU over "
    "the wall time (66.1 s against 40.2 s idle, 1.6x) is the second core's work. A "
    "step count that moves between benches is a change of the code: at 54f9707 "
    "the same fit took 4 222 500 steps (d4bcd01 since simulates no set twice).",
    "- Pairs of (b) and (c). 30 logging pairs and 16 sweep rounds (10 and 8 until "
    "2026-12-21), the logging pairs in parts spread over the bench beside (a)'s rounds: their"
    " pair ratios scatter by 8-12 % and in stretches of several pairs (at load 13, blocks of "
    "ten logging pairs of one run: 1.35, 1.20, 1.30; all thirty: 1.31, ±4.9 %; two "
    "consecutive runs of thirty at load 11: 1.231, 1.217); the docstring gives the figures. "
    "They add about 25 s of process CPU to (b) and 70 s to (c) (from the rounds' CPU at load "
    "13; the whole bench about 5.5 min on an idle machine).",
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


LABELS = {"bare": "bare `mj_step` (paper model, 6 dof, 4 actuators)",
          "twin": "`Twin.step` (paper, backlash on, 1 substep)",
          "loop:annibocc": "closed loop `annibocc`, `SimRig` (compiled path: the default)",
          "safe:annibocc": "closed loop `annibocc`, `open_rig(\"sim:\")` (SimRig + SafeRig; "
                           "compiled path)",
          "python:annibocc": "closed loop `annibocc`, `SimRig`, the Python loop "
                             "(`compiled=False`)",
          "pysafe:annibocc": "closed loop `annibocc`, `open_rig(\"sim:\")`, the Python loop "
                             "(`compiled=False`)",
          "loop:smc": "closed loop `smc`, `SimRig`", "loop:lqr": "closed loop `lqr`, `SimRig`",
          "loop:pid": "closed loop `pid`, `SimRig`",
          "numpy:annibocc": "closed loop `annibocc`, numpy backend, `SimRig`",
          "bare:physical": f"bare `mj_step` of the `{PHYSICAL}` model (physical structure)",
          "twin:physical": f"`Twin.step` (`{PHYSICAL}`, per control step)",
          "loop:physical": f"closed loop `lqr` on `{PHYSICAL}`, `SimRig` (per control step)",
          "part:sim_read": "`SimRig.read` (the sample: state, measurement, tau, flags)",
          "part:sim_rw": "`SimRig` read + write (write = `Twin.step`)",
          "part:safe_rw": "`open_rig(\"sim:\")` read + write (SafeRig over SimRig)",
          "part:reference": "reference sample (`paper` sinusoid)",
          "part:law": "law: `annibocc` `compute` (numba kernel)",
          "part:runlog": "run log row (`RunLog.put_step`)"}


@dataclass
class Goals:
    """The goal rows of a section (markdown) and, by name, the figures two runs of the
    bench are compared on (:func:`repeat_table`): each goal's ratio (an overhead of +36 % as
    1.36), and a calibration's seconds beside its ratio."""

    rows: list[str] = field(default_factory=list)
    figures: dict[str, float] = field(default_factory=dict)

    def append(self, row: str) -> None:
        """Add a goal row."""
        self.rows.append(row)

    def figure(self, name: str, value: float) -> None:
        """Record the figure ``name`` of this run."""
        self.figures[name] = float(value)


#: Two runs agree on a figure when the larger is at most this fraction above the smaller.
REPEAT_LIMIT = 0.10
#: How the name of a goal figure in seconds ends: CPU seconds (they follow the machine's
#: speed; the ratio beside them is the one expected to repeat) and wall seconds (the
#: calibrations' goals read them: they follow the load too).
SECONDS = ", CPU s"
WALL_SECONDS = ", wall s"


def apart(a: float, b: float) -> float:
    """How far apart two runs' figures are: the larger over the smaller, less 1 (0.05:
    5 %; the same for a ratio and its inverse).

    Raises
    ------
    ValueError
        If either is not a finite positive number.
    """
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        raise ValueError(f"apart needs two finite positive figures; got {a!r} and {b!r}")
    return max(a, b) / min(a, b) - 1.0


def repeat_table(a: dict[str, float], b: dict[str, float], limit: float = REPEAT_LIMIT
                 ) -> list[str]:
    """Markdown rows comparing two runs' figures (in ``a``'s order; a figure only one run
    has is shown with a dash): run A, run B, :func:`apart`, and whether they agree within
    ``limit``."""
    rows = [f"| figure | run A | run B | apart | within {100 * limit:g} % |",
            "|---|---:|---:|---:|---|"]
    for name in [*a, *(k for k in b if k not in a)]:
        x, y = a.get(name), b.get(name)
        if x is None or y is None:
            rows.append(f"| {name} | {'—' if x is None else f'{x:.4g}'} | "
                        f"{'—' if y is None else f'{y:.4g}'} | — | — |")
            continue
        d = apart(x, y)
        rows.append(f"| {name} | {x:.4g} | {y:.4g} | {100 * d:.1f} % | "
                    f"{'yes' if d <= limit else '**no**'} |")
    return rows


def run(args: argparse.Namespace) -> str:
    """Measure everything; return the markdown report."""
    return measure(args)[0]


def measure(args: argparse.Namespace) -> tuple[str, dict[str, float]]:
    """Measure everything; return the markdown report and the goals' figures
    (:class:`Goals`)."""
    load0 = _load()
    t_start = time.perf_counter()
    m = machine()
    lines = ["# Benchmarks", "",
             "Measured by `python tools/bench.py`. Every ratio is **paired**: the case and its "
             "baseline measured back to back in CPU time, the ratio taken per pair, then the "
             f"{TRIM:.0%}-trimmed geometric mean of the pair ratios; its **spread** is half "
             "the width of its 95 % moving-block bootstrap interval over the rounds (in "
             "percent of the ratio), and "
             "**halves** the same estimate over the first and the second half of the rounds "
             "(what two shorter runs say); the closed-loop goals of (a) are the ratio of the "
             "minima of short windows instead, with the same interval (the docstring says "
             "why). A goal is met when the whole interval is on its "
             "side, not met when the whole of it is on the other, and not decidable when it "
             "straddles the goal. See the docstring of `tools/bench.py`.", "",
             f"- machine: {m['cpu']}; {m['os']}",
             f"- versions: Python {m['python']}, MuJoCo {m['mujoco']}, numpy {m['numpy']}, "
             f"numba {m['numba']}, rerun {m['rerun']}",
             f"- load average (1, 5, 15 min): {load0} at the start", ""]
    later = [(k, fn) for k, fn in (("c", _batch_section), ("d", _calibrate_section),
                                   ("e", _startup_section))
             if k in args.sections and not (k == "d" and args.no_calibrate)]
    out: dict[str, tuple[list[str], Goals]] = {k: ([], Goals()) for k in "abcde"}
    single = SingleRig(args, chunks=len(later) + 1) if "a" in args.sections else None
    log_parts = LoggingParts(args, chunks=len(later) + 1) if "b" in args.sections else None
    for i in range(len(later) + 1):
        for parts in (single, log_parts):
            if parts is not None:
                parts.collect(i)
        if i < len(later):
            key, section = later[i]
            section(args, *out[key])
    if single is not None:
        _single_rig_section(single, *out["a"])
    if log_parts is not None:
        _logging_section(log_parts, *out["b"])
    goals = Goals()
    for sec_lines, sec_goals in out.values():
        lines += sec_lines
        goals.rows += sec_goals.rows
        goals.figures.update(sec_goals.figures)
    lines += ["## Goals", "",
              "| goal | measured | spread (95 % interval; halves) | status |",
              "|---|---:|---|---|", *goals.rows, "",
              f"Load average (1, 5, 15 min): {load0} at the start, {_load()} at the end; the "
              f"bench took {time.perf_counter() - t_start:.0f} s.", "", *NOTES]
    return "\n".join(lines), goals.figures


#: The SafeRig goal's two loops, run next to each other in every round of (a).
SAFE_PAIR = ("safe:annibocc", "loop:annibocc")


def single_rig_cases(n_bare: int, dur: float, physical: bool
                     ) -> dict[str, Callable[[], np.ndarray]]:
    """Section (a)'s cases (``bare`` the baseline), each run once (the warm-up: numba's cache
    load, imports, first-touch memory)."""
    cases: dict[str, Callable[[], np.ndarray]] = {
        "bare": BareStep("paper", n_bare), "twin": TwinStep("paper", n_bare),
        "loop:annibocc": Loop("annibocc", dur), "safe:annibocc": Loop("annibocc", dur, safe=True),
        "python:annibocc": Loop("annibocc", dur, compiled=False),
        "pysafe:annibocc": Loop("annibocc", dur, safe=True, compiled=False),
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
    for fn in cases.values():
        fn()
    return cases


def chunk_sizes(rounds: int, chunks: int) -> list[int]:
    """``rounds`` split into at most ``chunks`` nearly equal, non-empty parts."""
    k = max(1, min(chunks, rounds))
    return [rounds * (i + 1) // k - rounds * i // k for i in range(k)]


class SingleRig:
    """Section (a)'s cases and rounds, the rounds taken in ``chunks`` parts spread over the
    bench (before, between and after the other sections): a slow stretch of the machine
    lasting minutes then weighs on a part of the rounds, not on all of them."""

    def __init__(self, args: argparse.Namespace, chunks: int) -> None:
        self.rounds = max(1, args.repeats)
        self.n_bare = 500 if args.quick else 2000
        self.dur = 0.1 if args.quick else args.duration
        self.physical = _has_physical()
        self.cases = single_rig_cases(self.n_bare, self.dur, self.physical)
        self.chunks = max(1, min(chunks, self.rounds))
        self.parts: list[Rounds] = []

    def collect(self, i: int) -> None:
        """Take chunk ``i`` of the rounds (none past the last chunk)."""
        sizes = chunk_sizes(self.rounds, self.chunks)
        if i < len(sizes):
            n = sizes[i]
            if i > 0:  # warm again after the other sections (caches, the allocator)
                for fn in self.cases.values():
                    fn()
            self.parts.append(paired_rounds(self.cases, "bare", n, seed=i,
                                            adjacent=[SAFE_PAIR]))

    def result(self) -> Rounds:
        """Every chunk's rounds, in the order taken."""
        parts = self.parts or [paired_rounds(self.cases, "bare", self.rounds,
                                             adjacent=[SAFE_PAIR])]
        first = parts[0]
        out = Rounds(first.base, {k: [] for k in first.samples},
                     {k: [] for k in first.before}, {k: [] for k in first.after})
        for part in parts:
            for mine, theirs in ((out.samples, part.samples), (out.before, part.before),
                                 (out.after, part.after)):
                for k, v in theirs.items():
                    mine[k].extend(v)
        return out


def _single_rig_section(single: SingleRig, lines: list[str], goals: Goals) -> None:
    """Section (a), from the rounds ``single`` took."""
    s, rounds, n_bare, dur = single.result(), single.rounds, single.n_bare, single.dur
    cases, physical = single.cases, single.physical
    lines += ["## (a) Single rig: CPU time per step (`time.thread_time`)", "",
              f"{rounds} rounds, taken in {len(single.parts)} parts spread over the bench "
              "(before, between and after the other sections); in each round, a bare "
              "`mj_step` sample, then every case in an order "
              "shuffled per round, each followed by another bare sample (every case between "
              "two; the two ANNIBOCC loops, `SimRig` and `open_rig`, always next to each "
              "other, for the SafeRig goal's direct ratio); bare and `Twin.step` samples of "
              f"{n_bare} steps, closed loops of {dur:g} s at 1 kHz (paper reference). **× bare "
              "mj_step**: the paired ratio (each sample "
              "over the mean of the bare samples around it); **µs/step**: the typical cost in "
              "this run (trimmed geometric mean over the rounds). **min µs/step** and **× bare "
              f"(minima)**: the estimate the bench used before (every {WINDOW} steps timed, "
              "each window's minimum over the rounds, summed), for comparison.", "",
              "| what | µs/step | × bare mj_step | spread | min µs/step | × bare (minima) |",
              "|---|---:|---:|---:|---:|---:|"]
    for key in s.samples:
        if key.startswith("part:"):
            continue
        r = s.vs_base(key) if key != "bare" else None
        lines.append(f"| {LABELS[key]} | {s.typical(key) * 1e6:.2f} | "
                     f"{r.value if r else 1.0:.2f} | {_pct(r.spread) if r else '—'} | "
                     f"{per_unit_min(s.samples[key]) * 1e6:.2f} | {s.min_ratio(key):.2f} |")
    _quiet_text(s, lines)
    _parts_table(s, n_bare, lines)
    _single_rig_goals(s, goals)
    lines.append("")
    if physical:
        _physical_text(s, cases["twin:physical"].twin.n_substeps, lines)
    else:
        lines += [f"(no `{PHYSICAL}` preset with the physical structure in this tree: its rows "
                  "are left out)", ""]


def _quiet_text(s: Rounds, lines: list[str]) -> None:
    """(a)'s sentence on the quietest quarter of the pairs against all of them."""
    q = {k: (s.vs_base_quiet(k).value, s.vs_base(k).value) for k in SAFE_PAIR}
    edge = np.quantile(s.base_cost("loop:annibocc"), 0.25) * 1e6
    lines += ["", "In the quietest quarter of the pairs (their bare samples the fastest of the "
              f"run: bare `mj_step` up to {edge:.2f} µs): {LABELS['loop:annibocc']} "
              f"{q['loop:annibocc'][0]:.2f}×, through `open_rig` {q['safe:annibocc'][0]:.2f}× "
              f"(all pairs: {q['loop:annibocc'][1]:.2f}×, {q['safe:annibocc'][1]:.2f}×): the "
              "ratio itself moves with the machine's contention (interpreted Python and "
              "MuJoCo's C do not slow alike), which pairing does not cancel: the gap between "
              "the two is that effect in this run."]


def _pct(spread: float) -> str:
    return "—" if math.isnan(spread) else f"±{spread:.1f} %"


def _parts_table(s: Rounds, n_bare: int, lines: list[str]) -> None:
    """The parts of (a)'s closed-loop step, each alone."""
    lines += ["", "Parts of the closed-loop ANNIBOCC step on the paper preset, each alone in the "
              f"same rounds ({n_bare} calls a sample; the read and write of a rig at rest, the "
              "law at a fixed state):", "",
              "| part | µs/call | × bare mj_step | spread | × bare (minima) |",
              "|---|---:|---:|---:|---:|"]
    parts = [k for k in s.samples if k.startswith("part:")]
    for key in parts:
        r = s.vs_base(key)
        lines.append(f"| {LABELS[key]} | {s.typical(key) * 1e6:.2f} | {r.value:.2f} | "
                     f"{_pct(r.spread)} | {s.min_ratio(key):.2f} |")
    b0 = s.typical("bare")
    layer = s.vs_base("part:safe_rw").value - s.vs_base("part:sim_rw").value
    above = s.vs_base("twin").value - 1.0
    lines.append(f"| the SafeRig layer alone (the two rows above it, subtracted) | "
                 f"{layer * b0 * 1e6:.2f} | {layer:.2f} | | |")
    lines.append(f"| `Twin.step` above bare `mj_step` | {above * b0 * 1e6:.2f} | {above:.2f} | "
                 "| |")


def _single_rig_goals(s: Rounds, goals: Goals) -> None:
    """(a)'s goal rows."""
    def times(v: float) -> str:
        return f"{v:.2f}×"

    def plus(v: float) -> str:
        return f"{100 * (v - 1):+.1f} %"

    for key, what in (("loop:annibocc", "ANNIBOCC closed loop (`SimRig`)"),
                      ("safe:annibocc", "ANNIBOCC closed loop through `open_rig(\"sim:\")`")):
        r = s.vs_base_minima(key)
        goals.append(f"| {what} ≤ {GOAL_LOOP:g}× bare `mj_step` (minima) | {times(r.value)} "
                     f"(paired {times(s.vs_base(key).value)}) | {_fmt_ratio(r, times)} | "
                     f"{goal_status(r, GOAL_LOOP)} |")
        goals.figure(f"{what} / bare `mj_step` (minima)", r.value)
    r = s.vs(*SAFE_PAIR, direct=True)
    goals.append(f"| SafeRig layer ≤ +{100 * (GOAL_SAFE - 1):.0f} % over the bare `SimRig` loop | "
                 f"{plus(r.value)} (minima {plus(s.min_ratio(*SAFE_PAIR))}) | "
                 f"{_fmt_ratio(r, plus)} | {goal_status(r, GOAL_SAFE)} |")
    goals.figure("SafeRig loop / bare `SimRig` loop", r.value)


def _physical_text(s: Rounds, sub: int, lines: list[str]) -> None:
    """(a)'s paragraph on the physical structure."""
    tw = s.vs("twin:physical", "twin")
    bare_p = s.vs_base("bare:physical").value
    loop_p, loop_i = s.vs_base("loop:physical").value, s.vs_base("loop:lqr").value
    lines += [f"Physical structure (`{PHYSICAL}`, {sub} physics substeps per control step "
              f"of {PRESETS[PHYSICAL].control_period * 1e3:g} ms; the paper twin: 1 of 1 ms): "
              f"`Twin.step` costs {tw.value:.2f}× the ideal paper twin's per control step "
              f"(spread {_pct(tw.spread)}), {tw.value / sub:.2f}× per physics substep; its bare "
              f"`mj_step` {bare_p:.2f}× the paper model's. Closed loop (LQR+I, `SimRig`): the "
              f"physical twin {loop_p:.2f}× the paper bare `mj_step` per control step "
              f"({loop_p / bare_p / sub:.2f}× the {sub} bare `mj_step`s of its own model a "
              f"control step holds), the ideal paper twin {loop_i:.2f}×.", ""]


def _logging_section(parts: LoggingParts, lines: list[str], goals: Goals) -> None:
    """Section (b), from the runs ``parts`` took."""
    long_dur, log_rounds = parts.duration, parts.rounds

    def plus(v: float) -> str:
        return f"{100 * (v - 1):+.1f} %"

    lines += ["## (b) Logging: the 25 s `heli2dof simulate` scenario", "",
              f"ANNIBOCC through `open_rig(\"sim:\")`, {long_dur:g} s at 1 kHz, off and on (rerun "
              f"`.rrd`): {log_rounds} runs with the recorder, each between two without it (off "
              f"on off on ... off), in {len(parts.parts)} parts spread over the bench (before, "
              "between and after the other sections); the recorder's creation, final flush and "
              "close included. "
              "**on / off**: the paired ratio (each run with it over the mean of the two "
              "around it, then the trimmed geometric mean); off and on: "
              "the typical run (trimmed geometric mean); the ratio of the minima beside it.", "",
              "| | off | on | on / off | spread | minima |", "|---|---:|---:|---:|---:|---:|"]
    r_log, m_log = None, math.nan
    for key, what in (("proc", "process CPU, every thread (the goal's figure)"),
                      ("thread", "control thread CPU"), ("wall", "wall time (noise under load)")):
        on, off = parts.pairs(key)
        r = pair_ratio(on, off)
        mins = ratio_of_mins(parts.runs("on", key), parts.runs("off", key))
        if r_log is None:
            r_log, m_log = r, mins
        lines.append(f"| {what} | {float(trimmed_log_mean(parts.runs('off', key))):.3f} s | "
                     f"{float(trimmed_log_mean(on)):.3f} s | {plus(r.value)} | "
                     f"{_pct(r.spread)} | {plus(mins)} |")
    lines += ["", f"The `.rrd` file: {parts.parts[-1]['rrd_bytes'][0] / 1e6:.1f} MB.", ""]
    goals.append(f"| logging ≤ +{100 * (GOAL_LOGGING - 1):.0f} % on the {long_dur:g} s scenario "
                 f"(process CPU) | {plus(r_log.value)} (minima {plus(m_log)}) | "
                 f"{_fmt_ratio(r_log, plus)} | "
                 f"{goal_status(r_log, GOAL_LOGGING)} |")
    goals.figure("logging on / off (process CPU)", r_log.value)


def _batch_section(args: argparse.Namespace, lines: list[str], goals: Goals) -> None:
    """Section (c)."""
    quick = args.quick
    n_rigs = 1024
    bdur = 0.02 if quick else args.batch_duration
    b_rounds = 1 if quick else args.batch_repeats
    lines += [f"## (c) {n_rigs} rigs on `mujoco.batch`: CPU time of the calling thread", "",
              f"{round(bdur * 1000)} control steps per rig, {os.cpu_count()} threads; each "
              f"round one loop and the `Batch.rollout` replay of its controls on the same batch "
              f"(physics only), {b_rounds} rounds.", "",
              "| rigs N | loop | loop µs/rig-step | physics (replay) µs/rig-step | "
              "loop / physics rate | spread | minima |", "|---:|---|---:|---:|---:|---:|---:|"]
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
    if nb == 1:
        cases.append(("the bound: the sweep row's controls applied again by `Batch.step` "
                      "alone, one call a control step (no law, no Python around it)",
                      step_only_case(sweep)))
    first: Ratio | None = None
    first_min = math.nan
    proc: list[str] = []
    for label, case in cases:
        case(False)  # warm-up
        br = batch_rounds(case, b_rounds)
        frac = pair_ratio(br["physics"], br["loop"])
        if first is None:
            first, first_min = frac, ratio_of_mins(br["physics"], br["loop"])
        pr = pair_ratio(br["physics:proc"], br["loop:proc"])
        proc.append(f"{pr.value:.0%} ({_pct(pr.spread)})")
        lines.append(f"| {n_rigs} | {label} | {float(trimmed_log_mean(br['loop'])) * 1e6:.3f} | "
                     f"{float(trimmed_log_mean(br['physics'])) * 1e6:.3f} | {frac.value:.0%} | "
                     f"{_pct(frac.spread)} | {ratio_of_mins(br['physics'], br['loop']):.0%} |")
    lines += ["", "`rollout` is one call of MuJoCo's batch engine for the whole run (no Python "
              "per step); the loops call `Batch.step` once per control step. **loop / physics "
              "rate**: the paired ratio (each loop over the replay right after it, per round, "
              "then the trimmed geometric mean); the ratio of the minima beside it. The same "
              "paired ratio in process CPU (every thread's: the work, whichever thread did it, "
              f"not the rate): {', '.join(proc)}, in the rows' order.", ""]
    goals.append(f"| `heli2dof sweep -n {n_rigs}` loop ≥ {GOAL_BATCH:.0%} of "
                 f"`mujoco.batch` physics (same controls replayed) | {first.value:.0%} (minima "
                 f"{first_min:.0%}) | "
                 f"{_fmt_ratio(first, lambda v: f'{v:.0%}')} | "
                 f"{goal_status(first, GOAL_BATCH, at_most=False)} |")
    goals.figure("sweep loop / physics rate", first.value)


def _calibrate_row(what: str, goal: float, wall: float, probe: InterleavedProbe,
                   by_wall: bool = False) -> str:
    """A calibrate goal row: one sample, its CPU seconds (the goal's figure, which follows
    the machine's speed) and beside it its CPU per simulated physics step in bare
    ``mj_step`` calls timed through it (:class:`InterleavedProbe`: the ratio that repeats).
    ``by_wall``: the goal is the wall time instead, the process CPU beside it (a fit that
    spreads its work over the process's cores: its process CPU counts every thread, the user
    waits the wall time, which only an otherwise idle machine measures). Both rows of (d)
    are: the physical fit's ``Batch.rollout`` calls since 14590eb, the 30 s fit's
    ``mujoco.rollout`` calls on ``os.cpu_count()`` threads (``LogSimulator(nthread=)``).
    Their threads do the work, not wait for it: the 30 s fit at load 9-10 (2026-12-21
    15:25-15:35, main 2af4ddf), its rollouts on 2 threads: 49.7 s process CPU (the two
    rollout threads 15.1 s each, the main thread 17.0 s, 2.4 s in two others), 212.7 s wall;
    the same fit (106 simulation calls, 99.24 %) on 1 thread: 59.3 s CPU, 339.5 s wall; a
    persistent rollout pool idle for 2 s after a call: 0 s CPU, and its calling thread
    0.01 s through five calls (it sleeps while the pool works). Its process CPU over the wall
    time (1.6x idle) is work done in parallel, not a spin; judged on CPU, the row would count
    the second core's work as the user's wait."""
    c = np.asarray(probe.costs) * 1e6
    figure, other = (wall, probe.cpu) if by_wall else (probe.cpu, wall)
    kind, other_kind = ("wall", "process CPU") if by_wall else ("process CPU", "wall")
    load = os.getloadavg()[0]
    return (f"| {what} ≤ {goal:g} s ({kind}; one sample) | {figure:.1f} s "
            f"({other:.1f} s {other_kind}; load {load:.1f} at its end); "
            f"{probe.per_step():.2f}× bare `mj_step` per simulated step "
            f"({probe.work() / 1e6:.1f} M bare `mj_step`s, {probe.set_steps / 1e6:.2f} M steps) "
            f"| — (one sample; bare `mj_step` through it {np.median(c):.2f} µs, "
            f"{c.min():.2f}-{c.max():.2f} µs in {c.size} samples) | {_ok(figure <= goal)} |")


def _calibrate_section(args: argparse.Namespace, lines: list[str], goals: Goals) -> None:
    """Section (d)."""
    cal_s = 5.0 if args.quick else 30.0
    probe = InterleavedProbe()
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu, fit = calibrate_fit(cal_s, Path(tmp), probe)
    lines += ["## (d) Calibration", "",
              f"`heli2dof calibrate` of an AERO-style pitch step ({cal_s:g} s at 1 kHz, "
              "`tools/aero_step_csv.py`, yaw locked, base `paper`), one sample: "
              f"{cpu:.1f} s process CPU, {wall:.1f} s wall; fit {fit:.1f} %; "
              f"{probe.per_step():.2f}× bare `mj_step` per simulated step.", ""]
    goals.append(_calibrate_row(f"`calibrate` of a {cal_s:g} s log", GOAL_CALIBRATE_S, wall,
                                probe, by_wall=True))
    goals.figure(f"calibrate{WALL_SECONDS}", wall)   # the goal's figure
    goals.figure(f"calibrate{SECONDS}", cpu)
    goals.figure("calibrate, × bare `mj_step` per step", probe.per_step())
    phys_s = 5.0 if args.quick else 35.0
    probe = InterleavedProbe()
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu, fit = calibrate_physical_fit(phys_s, Path(tmp), probe)
    lines += [f"`heli2dof calibrate --params {PHYSICAL}` of a 2-DOF open-loop log ({phys_s:g} s "
              "at 500 Hz, both axes free, 10 V main then 10 V tail, `tools/aero_2dof_csv.py "
              f"--params {PHYSICAL_LOG_SOURCE.relative_to(ROOT)}`), "
              f"one sample: {cpu:.1f} s process CPU, {wall:.1f} s wall; fit "
              f"{fit['pitch']:.1f} % pitch, {fit['yaw']:.1f} % yaw; {probe.per_step():.2f}× "
              "bare `mj_step` per simulated step.", "",
              "Each calibration is one sample (tens of seconds to minutes): its CPU seconds "
              "follow the machine's speed during it. A bare `mj_step` sample of "
              f"{PROBE_STEPS} steps is taken before it, before each of its simulation calls "
              "(`LogSimulator.run`, the rollout's threads idle) and after it; the "
              "calibration's CPU between two samples over their mean per-step cost, summed, "
              "is its work in bare `mj_step`s (the samples' CPU left out of its figures), "
              "and that over the physics steps it simulated (parameter sets times the log's "
              "steps) the ratio beside the seconds: a change of the machine's speed cancels "
              "in it (Notes).",
              ""]
    goals.append(_calibrate_row(f"physical `calibrate` of a {phys_s:g} s, 500 Hz log",
                                GOAL_CALIBRATE_PHYSICAL_S, wall, probe, by_wall=True))
    goals.figure(f"physical calibrate{WALL_SECONDS}", wall)   # the goal's figure
    goals.figure(f"physical calibrate{SECONDS}", cpu)
    goals.figure("physical calibrate, × bare `mj_step` per step", probe.per_step())


def repeat_section(a: dict[str, float], b: dict[str, float]) -> list[str]:
    """The report's section of ``--repeat-check``: run A's and run B's goal figures, and
    the largest difference among the ratios and among the figures in seconds."""
    def worst(seconds: bool) -> str:
        d = [apart(a[k], b[k]) for k in a
             if k in b and k.endswith((SECONDS, WALL_SECONDS)) == seconds]
        return f"{100 * max(d):.1f} %" if d else "—"

    return ["## Run to run (`--repeat-check`)", "",
            "Two consecutive runs of the same sections; this report is run B. **apart**: the "
            "larger figure over the smaller, less 1 (an overhead compared as its ratio: "
            "+36 % as 1.36).", "", *repeat_table(a, b), "",
            f"The largest difference: {worst(False)} among the ratios, {worst(True)} among "
            "the figures in seconds (wall and CPU: they follow the machine's speed, the wall "
            "its load too; a calibration's goal reads its wall seconds, the CPU beside "
            "them).", ""]


def parser() -> argparse.ArgumentParser:
    """The command line of the bench."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=60, help="rounds of section (a)")
    p.add_argument("--duration", type=float, default=1.0, metavar="S",
                   help="closed-loop sample length of (a), s")
    p.add_argument("--log-repeats", type=int, default=30,
                   help="runs with the recorder in (b), each between two without")
    p.add_argument("--batch-repeats", type=int, default=16, help="rounds of (c)")
    p.add_argument("--batch-duration", type=float, default=0.2, metavar="S",
                   help="run length of (c), s")
    p.add_argument("--start-repeats", type=int, default=10,
                   help="fresh interpreters per start-up figure of (e)")
    p.add_argument("--sections", default="abcde", help="which sections to run, e.g. 'ab'")
    p.add_argument("--no-calibrate", action="store_true", help="leave out (d)")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    p.add_argument("--repeat-check", action="store_true",
                   help="run the bench twice and add how far apart the two runs' goal figures "
                        "are (the report written is the second run's)")
    p.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"),
                   help="markdown output path, '-' for stdout only")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the report and write it (default docs/benchmarks.md)."""
    args = parser().parse_args(argv)
    report, figures = measure(args)
    if args.repeat_check:
        first = figures
        report, figures = measure(args)
        report += "\n" + "\n".join(repeat_section(first, figures))
    print(report)
    if args.out != "-":
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(report)
        print(f"written {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
