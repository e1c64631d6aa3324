"""A batch of sweep runs on the batch engine, and one run through the single-rig path.

:func:`run_batch` runs a batch of a sweep's runs side by side on one
:class:`~twin.plant.batch.BatchTwin` (each rig its own drawn parameters) with the batched form
of the controller (a law that can, ANNIBOCC's compiled step, on the batch's threads too),
and reproduces per rig what ``heli2dof simulate`` does on ``sim:``
(:func:`twin.run.loop.run_closed_loop` on the twin behind the :class:`~twin.hal.safety.SafeRig`
safety layer):

- the controller sees the rig's measurement (encoders, plus the run's noise), the metrics use
  the true state;
- a measurement outside the safety envelope stops that rig (``EnvelopeBreach``), as does the
  controller's constraint breach, a non-finite output or an unstable physics step; the other
  rigs go on;
- the command is clamped to the rig's voltage limits (the safety layer's clamp);
- each rig's figures are :class:`~twin.run.metrics.RunMetrics`, those of ``simulate``'s summary.

A stopped rig is left out of the physics step (``BatchTwin.step(ids=...)``), and its row of
the controller's input is replaced by the reference itself, so that no law sees a stopped
rig's state again. An error the batch cannot pin on one rig (an exception without a rig index)
makes :func:`run_batch` run each rig of the batch alone, so that only the failing run ends as
a row with its error.

:func:`rerun` runs one run through the single-rig path itself (with a recorder), for the
sweep's worst runs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from math import isfinite
from pathlib import Path
from typing import Any

import numpy as np

from controllers import REGISTRY, ControllerError, controller_entry, make_controller, make_reference
from controllers.errors import ConstraintBreach
from twin.errors import TwinError
from twin.hal.base import EnvelopeBreach, StateSample
from twin.hal.safety import Envelope, SafeRig
from twin.hal.sim import SimRig
from twin.plant.batch import BatchTwin, BatchUnstable, batch_threads
from twin.plant.params import HeliParams, ParameterError
from twin.run.loop import RunResult, run_closed_loop, summarize
from twin.run.metrics import RunMetrics
from twin.run.scenario import run_metadata, scenario_k_a
from twin.sweep import _kernel
from twin.sweep.sampling import NOISE_BLOCK, NoiseStream, RunSample, SweepSpec, sample_run

__all__ = ["BATCH_LAWS", "run_batch", "run_samples", "rerun", "NoisyRig", "failed_row",
           "summary_row"]

log = logging.getLogger(__name__)

#: The batched form of every law, by registry name (from the controller registry).
BATCH_LAWS: dict[str, type] = {name: e.batch for name, e in REGISTRY.items()
                               if e.batch is not None}

Progress = Callable[[int, int], None]


def _controller_kwargs(spec: SweepSpec) -> dict[str, Any]:
    """The controller keywords of ``simulate``: the gains, and the generator of a law that
    draws random numbers (``default_rng(seed)``)."""
    kw = dict(spec.gains)
    if controller_entry(spec.controller).uses_rng:
        kw["rng"] = np.random.default_rng(spec.seed)
    return kw


#: What a run of one draw may raise that is the draw's outcome, not a bug: a parameter rule
#: the draw breaks, the twin going unstable or refusing a command, the law failing
#: (non-finite output). Anything else (a TypeError, an AttributeError, ...) is a bug in the
#: project and propagates: it must not become a failed row or a silent rerun.
RUN_ERRORS: tuple[type[Exception], ...] = (ParameterError, TwinError, ControllerError)


def run_batch(spec: SweepSpec, indices: Sequence[int], *, nthread: int | None = None,
              progress: Progress | None = None) -> list[dict[str, Any]]:
    """Run the sweep's runs ``indices`` side by side; one table row per run, in order.

    Parameters
    ----------
    spec
        The sweep.
    indices
        Run indices of this batch.
    nthread
        Threads of the batch engine (``None``: every CPU).
    progress
        Optional ``(k, n_steps)`` callback, about every 1 % of the run.

    A run that raises one of :data:`RUN_ERRORS` gets a failed row (a batch that raises is
    rerun one run at a time, to find the run); any other exception propagates.
    """
    nominal = spec.nominal()
    samples: list[RunSample] = []
    rows: dict[int, dict[str, Any]] = {}
    for i in indices:
        try:
            samples.append(sample_run(spec, i, nominal))
        except ParameterError as exc:   # a draw that breaks a parameter rule: its row says so
            rows[i] = failed_row(spec, i, exc)
    if samples:
        try:
            for s, row in zip(samples, run_samples(spec, samples, nominal, nthread=nthread,
                                                   progress=progress), strict=True):
                rows[s.index] = row
        except RUN_ERRORS as exc:   # a draw's failure (one rig of the batch): find which
            if len(samples) == 1:
                rows[samples[0].index] = failed_row(spec, samples[0].index, exc,
                                                    samples[0])
            else:
                log.warning("batch of %d runs failed (%s: %s); running each alone",
                            len(samples), type(exc).__name__, exc)
                for s in samples:
                    rows.update({r["index"]: r for r in run_batch(spec, [s.index],
                                                                  nthread=nthread)})
    return [rows[i] for i in indices]


def run_samples(spec: SweepSpec, samples: Sequence[RunSample], nominal: HeliParams, *,
                nthread: int | None = None,
                progress: Progress | None = None) -> list[dict[str, Any]]:
    """The batched closed loop of the module docstring over ``samples``; one row each."""
    n = len(samples)
    period = nominal.control_period
    batch = BATCH_LAWS.get(spec.controller) or controller_entry(spec.controller).batch
    kwargs = _controller_kwargs(spec)
    if getattr(batch, "threaded", False):   # the law's compiled step on the batch's threads
        kwargs["nthread"] = batch_threads(nthread)
    if getattr(batch, "lean", False):       # the loop reads only u_d: no diagnostics
        kwargs["diagnostics"] = False
    controller = batch(nominal.model(), period, n, **kwargs)
    reference = make_reference(spec.reference)
    metrics = RunMetrics(n, scenario_k_a(controller))
    n_steps = max(1, int(round(spec.duration / period)))
    every = max(1, n_steps // 100)
    envelopes = [Envelope.for_params(s.params) for s in samples]
    lo = np.array([e.pitch[0] for e in envelopes])
    hi = np.array([e.pitch[1] for e in envelopes])
    vmax = np.array([s.params.voltage_limits for s in samples])
    vmin = -vmax
    noisy = any(s.noise > 0 for s in samples)
    streams = [NoiseStream(s.seed, s.noise) for s in samples] if noisy else []
    noise = np.zeros((n, NOISE_BLOCK, 2))
    active = np.ones(n, dtype=bool)
    stop = ["completed"] * n
    breached = np.zeros(n, dtype=bool)
    sent, err = np.empty((n, 2)), np.empty((n, 2))   # the clamped commands, the errors
    wall0 = time.perf_counter()
    with BatchTwin([s.params for s in samples], nthread=nthread) as plant:
        plant.reset(np.array([s.initial_state for s in samples]))
        x_true = plant.state
        exact = plant.exact_sensors and not noisy     # what the rigs report: their state
        controller.reset()
        for k in range(n_steps):
            ids = _live(active)
            if ids is not None and not ids.size:
                break
            t = plant.time_of(0 if ids is None else int(ids[0]))
            ref = reference(t)
            x_meas = x_true if exact else plant.measured   # read, never written, by both
            if noisy:
                if k % NOISE_BLOCK == 0:
                    for i, st in enumerate(streams):
                        noise[i] = st.block() if st.std > 0 else 0.0
                x_meas[:, :2] += noise[:, k % NOISE_BLOCK]
            _stop_outside(x_meas, lo, hi, envelopes, stop, active)
            u_d = _compute(controller, t, x_meas, ref, active, stop, breached)
            ids = _live(active)
            if ids is not None and not ids.size:
                break
            # the safety layer's clamp: np.clip's floats, into the step's buffer
            if _kernel.AVAILABLE:
                _kernel.clamp(u_d, vmin, vmax, sent)
            else:
                np.minimum(np.maximum(u_d, vmin, out=sent), vmax, out=sent)
            ok, x_next = _step_plant(plant, sent, ids, stop, active)
            if ok is None:   # every rig stepped: whole arrays, no gathers
                y_d = np.asarray(ref.y_d, dtype=float)
                if _kernel.AVAILABLE and y_d.shape == (2,):   # a shared reference
                    _kernel.errors(x_true, y_d, err)
                else:
                    np.subtract(x_true[:, :2], ref.y_d, out=err)
                metrics.add(err, u_d, plant.tau, u_sent=sent)
            else:
                # (a new array: ``err`` stays the whole batch's buffer)
                err_ok = x_true[ok, :2] - np.broadcast_to(ref.y_d, (n, 2))[ok]
                metrics.add(err_ok, u_d[ok], plant.tau[ok], rigs=ok, u_sent=sent[ok])
            x_true = x_next
            if progress is not None and k % every == 0:
                progress(k, n_steps)
    _close(controller)
    wall = (time.perf_counter() - wall0) / n
    rows = []
    for i, s in enumerate(samples):
        summary = metrics.summary(i, period=period, stopped_early=stop[i] != "completed",
                                  stop_reason=stop[i], breached=bool(breached[i]), wall_s=wall)
        rows.append(summary_row(spec, s, summary))
    return rows


def _close(controller: Any) -> None:
    """End the threads of a law that has them (:class:`controllers.BatchANNIBOCC`)."""
    close = getattr(controller, "close", None)
    if close is not None:
        close()


def _live(active: np.ndarray) -> np.ndarray | None:
    """The active rigs' indices, or None if every rig is active (the common case: no
    index array)."""
    return None if active.all() else np.flatnonzero(active)


def _stop_outside(x_meas: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  envelopes: Sequence[Envelope], stop: list[str], active: np.ndarray) -> None:
    """The safety layer's envelope on what the rigs report: the active rigs outside theirs
    leave ``active`` with the ``EnvelopeBreach`` of ``SafeRig``."""
    pitch = x_meas[:, 0]
    if _kernel.AVAILABLE:   # the common case in one compiled pass
        every = _kernel.inside(x_meas, lo, hi)
    else:
        every = isfinite(x_meas.sum()) and (pitch >= lo).all() and (pitch <= hi).all()
    if every:
        return   # the common case: every rig inside, without a per-rig reduction
    inside = np.isfinite(x_meas).all(axis=1) & (pitch >= lo) & (pitch <= hi)
    for i in np.flatnonzero(active & ~inside):
        why = envelopes[i].violation(x_meas[i])
        stop[i] = f"EnvelopeBreach: {EnvelopeBreach(why)}"
        active[i] = False


def _step_plant(plant: BatchTwin, sent: np.ndarray, ids: np.ndarray | None, stop: list[str],
                active: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """One period of the rigs ``ids`` (None: all): ``(the rigs that stepped, None if all;
    the true states after it)``. Rigs whose physics failed leave ``active``."""
    try:
        x = plant.step(sent, ids=ids)   # ids None: no gathers
    except BatchUnstable as exc:
        for r, why in zip(exc.rigs, exc.reasons, strict=True):
            stop[r] = f"SimulationUnstable: {why}"
            active[r] = False
        base = np.arange(plant.n_rigs) if ids is None else ids
        return base[active[base]], plant.state
    return ids, x


def _compute(controller: Any, t: float, x_meas: np.ndarray, ref: Any, active: np.ndarray,
             stop: list[str], breached: np.ndarray) -> np.ndarray:
    """The batched law's ``u_d`` (N, 2); rigs it stops (constraint breach) leave ``active``.

    Stopped rigs are fed the reference itself (zero error), so that their rows never raise.
    """
    n = len(active)
    safe = None
    while True:
        if active.all():   # the common case: no stopped rig to mask
            x = x_meas
        else:
            if safe is None:
                safe = np.concatenate([np.broadcast_to(ref.y_d, (n, 2)),
                                       np.broadcast_to(ref.yd_dot, (n, 2))], axis=1)
            x = np.where(active[:, None], x_meas, safe)
        try:
            return np.asarray(controller.compute(t, x, ref).u_d)
        except ConstraintBreach as exc:
            if exc.rig is None or not active[exc.rig]:
                raise
            single = ConstraintBreach(exc.axis, exc.z1, exc.k_a, exc.t)   # as simulate says it
            stop[exc.rig] = f"constraint breach: {single}"
            breached[exc.rig] = True
            active[exc.rig] = False
            if not active.any():
                return np.zeros((n, 2))
        except ControllerError as exc:
            live = np.flatnonzero(active)
            if live.size != 1:   # not pinned on one rig: run_batch runs each rig alone
                raise
            stop[live[0]] = f"{type(exc).__name__}: {exc}"   # as run_closed_loop stops it
            active[live[0]] = False
            return np.zeros((n, 2))


# ------------------------------------------------------------------ table rows
def summary_row(spec: SweepSpec, sample: RunSample, summary: dict[str, Any]) -> dict[str, Any]:
    """A table row: index, seed, the draw, every figure of the summary (per-axis lists as
    ``_pitch`` / ``_yaw`` columns), and an empty ``error``."""
    row: dict[str, Any] = {"index": sample.index, "seed": sample.seed}
    row.update({f"f_{k}": v for k, v in sample.factors.items()})
    row.update({k: float(getattr(sample.params, k)) for k in sample.factors})
    row["theta0"], row["psi0"] = (float(v) for v in sample.initial_state[:2])
    row["noise_rad"] = sample.noise
    for key, value in summary.items():
        if isinstance(value, list):
            row[f"{key}_pitch"], row[f"{key}_yaw"] = (float(v) for v in value)
        else:
            row[key] = value
    row["error"] = None
    return row


def failed_row(spec: SweepSpec, index: int, exc: BaseException,
               sample: RunSample | None = None) -> dict[str, Any]:
    """The row of a run that raised: its index, seed (and draw if any) and the error."""
    from twin.sweep.sampling import run_seed

    row: dict[str, Any] = {"index": index, "seed": run_seed(spec.seed, index)}
    if sample is not None:
        row.update({f"f_{k}": v for k, v in sample.factors.items()})
    row["stopped_early"] = True
    row["stop_reason"] = f"error: {type(exc).__name__}: {exc}"
    row["error"] = f"{type(exc).__name__}: {exc}"
    return row


# ------------------------------------------------------------------ single-rig path
class NoisyRig:
    """A rig whose reported angles carry a run's encoder noise (between backend and
    safety layer, where a real sensor's noise is).

    Parameters
    ----------
    rig
        The backend (e.g. :class:`~twin.hal.sim.SimRig`).
    noise
        The run's :class:`~twin.sweep.sampling.NoiseStream`.
    """

    def __init__(self, rig: Any, noise: NoiseStream) -> None:
        self.rig = rig
        self.noise = noise
        self.params = rig.params
        self.period = rig.period

    def read(self) -> StateSample:
        """The backend's sample with noise added to the measured pitch and yaw."""
        s = self.rig.read()
        state = s.state.copy()
        state[:2] += self.noise.next()
        return StateSample(s.seq, s.t, state, s.tau, s.true_state, s.flags, s.rotor_speed)

    def __getattr__(self, name: str) -> Any:
        if name == "rig":
            raise AttributeError(name)
        return getattr(self.rig, name)


def rerun(spec: SweepSpec, index: int, *, rrd_path: Path | None = None,
          progress: Progress | None = None) -> tuple[RunResult, dict[str, Any]]:
    """Run ``index`` of ``spec`` through ``simulate``'s path (``run_closed_loop`` on the twin
    behind the safety layer), recorded to ``rrd_path`` if given; returns the result and its
    summary."""
    nominal = spec.nominal()
    sample = sample_run(spec, index, nominal)
    controller = make_controller(spec.controller, nominal.model(), nominal.control_period,
                                 **_controller_kwargs(spec))
    reference = make_reference(spec.reference)
    backend: Any = SimRig(sample.params, initial_state=sample.initial_state)
    if sample.noise > 0:
        backend = NoisyRig(backend, sample.noise_stream())
    rig = SafeRig(backend)
    meta = run_metadata(controller=controller, plant=sample.params, nominal=nominal,
                        reference=reference, duration=spec.duration,
                        rig_uri=f"sim: (sweep run {index})", backlash=True, seed=spec.seed)
    meta["sweep"] = {"index": index, "run_seed": sample.seed, "spec": spec.to_dict()}
    sink = None
    if rrd_path is not None:
        from twin.recording.recorder import recorder_for_cli

        sink = recorder_for_cli(rrd_path=rrd_path, model_params=sample.params)
    result = run_closed_loop(controller, rig, reference, spec.duration, sink=sink, meta=meta,
                             progress=progress)
    return result, summarize(result, scenario_k_a(controller))
