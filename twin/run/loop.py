"""Closed-loop runner: any controller, any rig, any reference, at a fixed period.

Where the law and the rig allow it (ANNIBOCC's numba backend on an ideal ``sim:`` rig), the
steps run in compiled chunks (:mod:`twin.run.compiled`), the same run bit for bit.

A breach of the output constraint, a controller or rig error, or Ctrl-C stops the run
safely: the rig is disarmed (motors zeroed) and closed, the reason is recorded, and
everything logged up to the stop is kept.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from controllers.base import Controller, Reference
from controllers.errors import ConstraintBreach, ControllerError
from twin.errors import TwinError
from twin.hal.base import Rig, RigError, StateSample
from twin.run.metrics import RunMetrics, default_max_missed, run_outcome
from twin.run.runlog import RunLog, StreamingRunLog, run_figures
from twin.run.takeoff import TakeOffPlanner
from twin.text import counted

__all__ = ["RunResult", "StepSink", "run_closed_loop", "summarize", "RealTimeOverrun"]

log = logging.getLogger(__name__)


class StepSink(Protocol):
    """Receives the run as it goes (e.g. the rerun recorder)."""

    def start(self, meta: dict[str, Any], runlog: RunLog) -> None:
        """Called once before the first step."""

    def update(self, n: int) -> None:
        """Rows ``[0, n)`` of the log are final; must be cheap (called every step of the
        Python loop; on the compiled path once per chunk of steps, with its last step)."""

    def finish(self, result: RunResult) -> None:
        """Called once after the rig is safe, on every stop path."""


@dataclass
class RunResult:
    """Outcome of :func:`run_closed_loop`."""

    log: RunLog | StreamingRunLog
    steps: int
    stopped_early: bool
    stop_reason: str
    wall_s: float
    period: float
    meta: dict[str, Any] = field(default_factory=dict)
    error: BaseException | None = None
    #: the first ``takeoff_steps`` steps followed the take-off transition (``--start-from
    #: rest``), the rest the scenario; ``takeoff`` describes it (None: no planner)
    takeoff_steps: int = 0
    takeoff: dict[str, Any] | None = None
    #: the missed-sample budget the run was held to (``stop_on_missed``), else None
    missed_budget: int | None = None
    #: samples the loop saw missed (it counts to the sample that broke the budget, which
    #: the log does not hold); None if it did not count
    samples_missed: int | None = None
    #: steps the compiled path ran (:mod:`twin.run.compiled`; 0: the Python loop ran all)
    compiled_steps: int = 0


class RealTimeOverrun(RuntimeError):
    """The host missed more samples of a real-time rig than its budget: it cannot keep the
    rig's rate."""


def run_closed_loop(
    controller: Controller,
    rig: Rig,
    reference: Callable[[float], Reference],
    duration: float,
    *,
    sink: StepSink | None = None,
    meta: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
    takeoff: TakeOffPlanner | None = None,
    max_missed: int | None = None,
    stop_on_missed: bool = False,
    keep_log: bool = True,
    compiled: bool = True,
) -> RunResult:
    """Run ``controller`` on ``rig`` tracking ``reference`` for ``duration`` seconds.

    Parameters
    ----------
    controller
        Any :class:`~controllers.base.Controller`; ``reset()`` is called first.
    rig
        Any :class:`~twin.hal.base.Rig`; it is opened, armed, and always disarmed and
        closed on return.
    reference
        Callable ``t -> Reference`` (s -> rad, rad/s, rad/s^2).
    duration
        Run length, s; the run has ``round(duration / rig.period)`` steps.
    sink
        Optional :class:`StepSink` (recorder) fed every step.
    meta
        Static metadata for the sink and the result, plus ``loop``: ``"compiled"``/``"python"``.
    progress
        Optional callback ``(k, n_steps)`` called about every 1 % of the run.
    max_missed, stop_on_missed
        With ``stop_on_missed``, stop the run (:class:`RealTimeOverrun`) as soon as more
        samples than ``max_missed`` were missed (gaps in the rig's sequence numbers: a
        host that cannot keep a real-time rig's rate), rather than run a garbled
        experiment; ``max_missed`` None: the default budget
        (:func:`~twin.run.metrics.default_max_missed`: 0 on ``sim:`` and lockstep rigs).
    takeoff
        Take off from the pose of the first sample (:mod:`twin.run.takeoff`): the run
        follows a transition to ``reference``'s start first, then ``reference`` whole for
        ``duration`` s; ``None`` starts ``reference`` at once, whatever the pose.
    keep_log
        Keep the whole run's arrays (``result.log.t``, ``state_true``, ...). False: the log
        streams in fixed chunks to the sink and the summary's running figures (against
        ``meta["k_a"]``): memory is bounded however long the run
        (:class:`~twin.run.runlog.StreamingRunLog`); the arrays are then not available.
    compiled
        Run the steps on the compiled path (:mod:`twin.run.compiled`: chunks of steps in
        one call each) where it is the Python loop's run bit for bit (ANNIBOCC's numba
        backend on an ideal ``sim:`` rig, bare or under its SafeRig layer); False: the
        Python loop always. The log and the summary are the same either way but for the
        timing columns: on the compiled path a compiled step's ``compute_s`` is NaN and its
        ``period_s`` its chunk's wall time over its steps (``result.compiled_steps`` counts
        them).

    Returns
    -------
    RunResult
        The filled log and how the run ended. KeyboardInterrupt is caught and recorded
        as ``stop_reason='interrupted'``.
    """
    run = _Run(controller, rig, reference, duration, sink, meta, keep_log, takeoff,
               compiled=compiled)
    rig.open()
    try:
        run.start(takeoff, max_missed, stop_on_missed)
        run.steps(progress)
    except ConstraintBreach as exc:
        run.stopped(f"constraint breach: {exc}", exc)
    except (ControllerError, TwinError, RigError, ValueError, RealTimeOverrun) as exc:
        run.stopped(f"{type(exc).__name__}: {exc}", exc)
    except KeyboardInterrupt as exc:
        run.stopped("interrupted", exc)
    except BaseException as exc:  # unexpected: still stop safely and close the recording
        run.abort(exc)
        raise
    return run.finish()


class _Run:
    """One run of :func:`run_closed_loop`: its state from the rig's opening to its result,
    in the steps the function names (start, the steps, a stop, the result)."""

    def __init__(self, controller: Controller, rig: Rig,
                 reference: Callable[[float], Reference], duration: float,
                 sink: StepSink | None, meta: dict[str, Any] | None, keep_log: bool,
                 takeoff: TakeOffPlanner | None, *, compiled: bool = True) -> None:
        self.controller, self.rig, self.reference, self.sink = controller, rig, reference, sink
        self.period = period = float(rig.period)
        self.n_steps = n_steps = max(1, int(round(duration / period)))
        self.meta = dict(meta or {})
        self.runlog = StreamingRunLog(
            self.meta.get("k_a"), keep=keep_log,
            capacity=n_steps + 1 + (0 if takeoff is None else takeoff.max_steps(period)))
        self.takeoff_steps, self.takeoff_doc = 0, None
        self.budget, self.missed = -1, 0
        controller.reset()
        self.stop_reason, self.stopped_early, self.error = "completed", False, None
        self.k = 0
        self.first: StateSample | None = None
        self.use_compiled = compiled   # try the compiled path (start() decides)
        self.compiled: Any = None   # a twin.run.compiled.CompiledLoop where it runs
        self.wall0 = time.perf_counter()

    def start(self, takeoff: TakeOffPlanner | None, max_missed: int | None,
              stop_on_missed: bool) -> None:
        """Start the sink, warm the law up, arm, read the first sample; plan the take-off
        and the missed-sample budget from it."""
        if self.use_compiled:
            from twin.run.compiled import compiled_loop  # numba's import only where used

            self.compiled = compiled_loop(self.controller, self.rig)
        # which path runs the steps, in the metadata the recording keeps (``/meta/run``)
        self.meta["loop"] = "python" if self.compiled is None else "compiled"
        if self.sink is not None:
            self.sink.start(self.meta, self.runlog)
        _warm_up(self.controller, self.reference)
        if self.compiled is not None:
            self.compiled.warm()
        self.rig.arm()
        first = self.first = self.rig.read()
        if stop_on_missed:
            # sim: and lockstep rigs step per command (no clock of their own to fall behind)
            real_time = not self.rig.lockstep
            self.budget = (default_max_missed(self.n_steps, real_time) if max_missed is None
                           else int(max_missed))
        if takeoff is not None:
            plan = takeoff.plan(self.reference, first.state)
            self.reference, self.takeoff_doc = plan, plan.describe()
            self.takeoff_steps = plan.steps(self.period)
            self.n_steps += self.takeoff_steps
            self.runlog.mark_segment(self.takeoff_steps)
            if self.takeoff_steps:
                log.info("take-off from %s rad over %.2f s", self.takeoff_doc["from_pose_rad"],
                         plan.duration)

    def steps(self, progress: Callable[[int, int], None] | None) -> None:
        """The control steps: read, reference, law, write, log (``self.k``: steps done)."""
        if self.compiled is not None:
            self.compiled.steps(self, progress)
            return
        self.python_steps(0, self.n_steps, progress, self.first.seq, time.perf_counter())

    def python_steps(self, k0: int, k1: int, progress: Callable[[int, int], None] | None,
                     expect: int, last: float) -> tuple[int, float, StateSample]:
        """Steps ``[k0, k1)`` of the Python loop (``self.k``: steps done, also on a raise).

        The compiled path (:mod:`twin.run.compiled`) runs its Python steps here too, one at
        a time between its chunks. ``expect``: the sequence number due; ``last``: the clock
        at the previous step's law call. Returns both for the next step, and the last sample.
        """
        # Hot-path locals: the loop body only does what it must per step (see
        # docs/benchmarks.md); the run log stores the step in one call.
        rig, first, n_steps, budget = self.rig, self.first, self.n_steps, self.budget
        read, write, compute = rig.read, rig.write, self.controller.compute
        reference, put_step = self.reference, self.runlog.put_step
        clock = time.perf_counter
        update = None if self.sink is None else self.sink.update
        every = max(1, n_steps // 100)
        t_start, k, sample = first.t, k0, first
        try:
            for k in range(k0, k1):
                sample = read() if k else first
                if sample.seq != expect and budget >= 0:
                    self._count_missed(sample, expect, k)
                expect = sample.seq + 1
                t = sample.t - t_start
                ref = reference(t)
                c0 = clock()
                out = compute(t, sample.state, ref)
                c1 = clock()
                write(out.u_d)
                put_step(k, t, sample, ref, out, rig.last_sent, c1 - c0, c0 - last)
                last = c0
                if update is not None:
                    update(k)
                if progress is not None and k % every == 0:
                    progress(k, n_steps)
            k = k1
        finally:
            self.k = k
        return expect, last, sample

    def _count_missed(self, sample: StateSample, expect: int, k: int) -> None:
        """Count the samples a gap in the sequence numbers skipped (``expect``: the one due);
        stop the run over its budget."""
        self.missed += max(0, sample.seq - expect)
        if self.missed > self.budget:
            first = self.first
            raise RealTimeOverrun(
                f"the host missed {counted(self.missed, 'sample')} of the rig by step {k} (budget "
                f"--max-missed {self.budget}): it cannot keep the rig's rate "
                f"(it ran at {100 * k / max(sample.seq - first.seq, 1):.0f} % of it)")

    def stopped(self, reason: str, error: BaseException) -> None:
        """The run stopped before its last step (the rig is made safe by :meth:`finish`)."""
        self.stop_reason, self.stopped_early, self.error = reason, True, error

    def abort(self, exc: BaseException) -> None:
        """An unexpected error: make the rig safe and close the recording (it propagates)."""
        _safe_stop(self.rig, self.runlog)
        if self.sink is not None:
            self.sink.finish(RunResult(
                log=self.runlog, steps=self.runlog.n, stopped_early=True,
                stop_reason=f"{type(exc).__name__}: {exc}", wall_s=self._wall(),
                period=self.period, meta=self.meta, error=exc))

    def finish(self) -> RunResult:
        """Make the rig safe; the run's result (handed to the sink too)."""
        runlog, budget = self.runlog, self.budget
        _safe_stop(self.rig, runlog)
        if self.stopped_early:
            log.warning("run stopped early at step %d: %s", self.k, self.stop_reason)
        result = RunResult(log=runlog, steps=runlog.n, stopped_early=self.stopped_early,
                           stop_reason=self.stop_reason, wall_s=self._wall(),
                           period=self.period, meta=self.meta, error=self.error,
                           takeoff_steps=min(self.takeoff_steps, runlog.n),
                           takeoff=self.takeoff_doc,
                           missed_budget=budget if budget >= 0 else None,
                           samples_missed=self.missed if budget >= 0 else None,
                           compiled_steps=(0 if self.compiled is None
                                           else self.compiled.compiled_steps))
        if self.sink is not None:
            self.sink.finish(result)
        return result

    def _wall(self) -> float:
        return time.perf_counter() - self.wall0
def _excitation(result: RunResult, lg: RunLog, lo: int, hi: int) -> dict[str, Any]:
    """:func:`twin.run.excitation.excitation_figures` of rows ``[lo, hi)``."""
    from twin.run.excitation import excitation_figures

    true = lg.state_true[lo:hi, :2]
    angles = np.where(np.isfinite(true), true, lg.state_measured[lo:hi, :2])
    plant = result.meta.get("plant") or {}
    flat = {k: v for sec in plant.values() if isinstance(sec, dict) for k, v in sec.items()}
    flat.update({k: v for k, v in plant.items() if not isinstance(v, dict)})
    stops = ((float(flat["pitch_min"]), float(flat["pitch_max"]))
             if "pitch_min" in flat and "pitch_max" in flat else None)
    return excitation_figures(angles, lg.tau[lo:hi], result.period, stops)


def _warm_up(controller: Controller, reference: Callable[[float], Reference]) -> None:
    """One throw-away step of the law before the rig is armed, then ``reset()``.

    A compiled law (the numba backend) compiles, or loads its cache, on its first call: a
    second or more on a cold machine. Inside the loop that is a stalled host; against a
    real-time rig its watchdog latches the outputs and the reference runs away from the
    plant (the barrier law then breaches at once). The rig is not armed yet, so the step
    moves nothing; a law that refuses the dummy state is left to the run to judge.
    """
    try:
        controller.compute(0.0, np.zeros(4), reference(0.0))
    except (ControllerError, ArithmeticError, ValueError) as exc:
        log.debug("warm-up step of %s failed (%s); the run decides", controller.name, exc)
    controller.reset()


#: What a rig's read, disarm or close may raise on a stop path (the link may be why the run
#: stopped): logged, and the stop goes on. Anything else is a bug and propagates, after
#: ``close`` has run.
_STOP_ERRORS = (RigError, TwinError, OSError)


def _safe_stop(rig: Rig, runlog: RunLog | StreamingRunLog) -> None:
    """Disarm and close on every path; fill the last period's applied tau if readable."""
    try:
        if runlog.n:
            final = rig.read()
            runlog.set_final_tau(final.tau)
    except _STOP_ERRORS as exc:  # the link may be the reason we stopped
        log.info("no final sample after stop: %s", exc)
    try:
        try:
            rig.disarm()
        except _STOP_ERRORS as exc:
            log.error("disarm failed during safe stop: %s", exc)
    finally:
        try:
            rig.close()
        except _STOP_ERRORS as exc:
            log.error("close failed during safe stop: %s", exc)


def summarize(result: RunResult, k_a: np.ndarray, *, max_missed: int = 0,
              tracks: bool = True) -> dict[str, Any]:
    """Figures of merit of a run (the ``--summary`` JSON body, less the run's names).

    Errors use the true state where the rig knows it (the twin), else the measurement.
    ``constraint_breaches`` counts steps with ``|theta - theta_d| >= k_a`` on either axis.
    The figures are those of :class:`~twin.run.metrics.RunMetrics` (one source for single
    runs and sweeps), plus what the run's log says about how its commands reached the
    plant, and the run's ``outcome`` (:func:`~twin.run.metrics.run_outcome`):

    - ``samples_missed``: gaps in the rig's sequence numbers (samples never read);
    - ``max_missed``: the budget they are held to;
    - ``watchdog_latched_steps``: steps whose outputs a watchdog held at zero (the host's
      safety layer, flag ``watchdog``, or the rig's, ``rig_watchdog``);
    - ``sensor_fault_steps``: steps whose sample carried the rig's sensor-fault report
      (``rig_sensor_fault``).

    After a take-off from rest (``result.takeoff_steps`` > 0), the figures above are those of
    the scenario alone (its ``steps`` and ``duration_s`` too), and ``takeoff`` holds the
    transition's: where it started, how long it took, its error, breaches and voltages, and
    whether it ``completed``. Breaches of either count against the outcome; the watchdog,
    missed-sample and sensor-fault counts cover the whole run.

    Parameters
    ----------
    max_missed
        Missed samples allowed before the outcome is ``degraded``.
    tracks
        The law tracks the reference (its registry entry's ``tracks``): breaches count.
    """
    lg = result.log
    n = lg.n
    k0 = min(result.takeoff_steps, n)   # steps of the take-off transition, then the scenario
    breached = isinstance(result.error, ConstraintBreach)
    # the log's figures: running ones of a streamed log, else from its arrays
    figs = run_figures(lg, k_a, k0)

    def figures(metrics: RunMetrics, breach_stop: bool) -> dict[str, Any]:
        return metrics.summary(0, period=result.period, stopped_early=result.stopped_early,
                               stop_reason=result.stop_reason, breached=breach_stop,
                               wall_s=result.wall_s)

    out = figures(figs.after, breached and (n > k0 or k0 == 0))   # no take-off: here
    breaches = out["constraint_breaches"]
    if result.takeoff is not None:
        tk = figures(figs.before, breached and n <= k0)
        out["takeoff"] = {**result.takeoff, "steps": k0, "completed": n > k0, **{
            key: tk[key] for key in ("rms_error_rad", "max_abs_error_rad", "max_error_over_ka",
                                     "constraint_breaches", "max_abs_u_d", "max_abs_tau",
                                     "saturated_fraction")}}
        breaches += tk["constraint_breaches"]
    missed = max(figs.missed, result.samples_missed or 0)
    faults = figs.sensor_faults
    out.update(samples_missed=missed, max_missed=int(max_missed),
               watchdog_latched_steps=figs.latched, sensor_fault_steps=faults)
    if not tracks:   # an open-loop profile: what an identification needs, not tracking
        out["excitation"] = _excitation(result, lg, k0, n)
    out["outcome"] = run_outcome(
        stopped_early=result.stopped_early, stop_reason=result.stop_reason,
        breached_stop=breached, breaches=breaches, tracks=tracks,
        samples_missed=missed, max_missed=max_missed,
        watchdog_steps=out["watchdog_latched_steps"], sensor_fault_steps=faults)
    return out
