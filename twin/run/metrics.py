"""Figures of merit of closed-loop runs, accumulated step by step over one or many rigs.

One source for every run's metrics: :func:`twin.run.loop.summarize` feeds a whole run log
to a :class:`RunMetrics` of one rig, and a batched sweep feeds its rigs one control step at
a time (their logs would not fit in memory). The figures (per axis [pitch, yaw]):

- ``rms_error_rad``, ``max_abs_error_rad``, ``max_error_over_ka``: the output error
  ``theta - theta_d`` (true state where the rig knows it), rad;
- ``constraint_breaches``: steps with ``|error| >= k_a`` on either axis (at least 1 when the
  run was stopped by the controller's constraint breach);
- ``input_total_variation``: ``sum |tau_k - tau_{k-1}|`` of the applied voltages, V;
- ``max_abs_u_d``, ``max_abs_tau``: peak commanded and applied voltages, V;
- ``saturated_fraction``: the fraction of steps whose command was clamped on its way to the
  rig (``u_sent != u_d``: beyond the voltage limits of the safety layer), 1.

A run's **outcome** (:func:`run_outcome`) is ``completed`` only if every control step's
command reached the plant as sent and nothing went wrong; everything else is named:

- ``breached``: a constraint breach (the run was stopped by the law, or a law that does not
  stop itself ran on through breaches);
- ``degraded (N samples missed)``: more samples were missed (a real-time host that fell
  behind its rig) than the budget ``max_missed`` allows;
- ``watchdog latched for N steps``: a watchdog held the outputs at zero for N steps while
  the run went on;
- ``sensor fault (N steps)``: the rig reported a sensor fault (injected or detected), even
  if the host never saw the faulty sample;
- ``stopped: REASON``: any other early stop (a rig, link or controller fault, Ctrl-C).

Several apply at once as a list joined with ``"; "``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.run import _metrics_kernel
from twin.text import counted

__all__ = ["RunMetrics", "run_outcome", "COMPLETED", "REAL_TIME_MISSED_FRACTION",
           "default_max_missed"]

#: The outcome of a run that completed (exit status 0); every other outcome exits 1.
COMPLETED = "completed"
#: Default budget of missed samples against a real-time rig, as a fraction of the steps
#: (0.1 %: 25 samples in the 25 s scenario at 1 kHz); none in lockstep or on ``sim:``.
REAL_TIME_MISSED_FRACTION = 1e-3


def default_max_missed(steps: int, real_time: bool) -> int:
    """The ``--max-missed`` default: 0 in lockstep and on ``sim:``; in real time
    :data:`REAL_TIME_MISSED_FRACTION` of the run's ``steps`` (at least 1)."""
    return max(1, int(REAL_TIME_MISSED_FRACTION * steps)) if real_time else 0


def run_outcome(*, stopped_early: bool, stop_reason: str, breached_stop: bool,
                breaches: int, tracks: bool = True, samples_missed: int = 0,
                max_missed: int = 0, watchdog_steps: int = 0,
                sensor_fault_steps: int = 0) -> str:
    """The named outcome of a run (see the module docstring); ``"completed"`` or not.

    Parameters
    ----------
    stopped_early, stop_reason
        How the loop ended (:class:`~twin.run.loop.RunResult`).
    breached_stop
        The law stopped the run with a constraint breach.
    breaches
        Steps with ``|error| >= k_a`` on either axis.
    tracks
        The law tracks the reference (breaches count against it).
    samples_missed
        Samples the host never read (gaps in the rig's sequence numbers).
    max_missed
        Budget of missed samples (``--max-missed``).
    watchdog_steps
        Steps whose outputs a watchdog (the host's or the rig's) held at zero.
    sensor_fault_steps
        Steps whose sample carried the rig's sensor-fault report.
    """
    parts = []
    if breached_stop or (tracks and breaches > 0):
        parts.append("breached")
    if stopped_early and not breached_stop:
        parts.append(f"stopped: {stop_reason}")
    if samples_missed > max_missed:
        parts.append(f"degraded ({counted(samples_missed, 'sample')} missed)")
    if watchdog_steps:
        parts.append(f"watchdog latched for {counted(watchdog_steps, 'step')}")
    if sensor_fault_steps:
        parts.append(f"sensor fault ({counted(sensor_fault_steps, 'step')})")
    return "; ".join(parts) if parts else COMPLETED


class RunMetrics:
    """Running metrics of ``n_rigs`` runs judged against the bound ``k_a`` (rad, per axis).

    Parameters
    ----------
    n_rigs
        Number of runs accumulated side by side.
    k_a
        Output-error bound [pitch, yaw], rad.
    """

    def __init__(self, n_rigs: int, k_a: np.ndarray) -> None:
        n = int(n_rigs)
        self.k_a = np.asarray(k_a, dtype=float)
        self.steps = np.zeros(n, dtype=np.int64)
        self.breaches = np.zeros(n, dtype=np.int64)
        self._sumsq = np.zeros((n, 2))
        self._max_err = np.zeros((n, 2))
        self._tv = np.zeros((n, 2))
        self._prev_tau = np.zeros((n, 2))
        self._has_tau = np.zeros(n, dtype=bool)
        self._max_u = np.zeros((n, 2))
        self._max_tau = np.zeros((n, 2))
        self._saturated = np.zeros((n, 2), dtype=np.int64)

    def add(self, err: np.ndarray, u_d: np.ndarray, tau: np.ndarray,
            rigs: np.ndarray | None = None, u_sent: np.ndarray | None = None) -> None:
        """Add control steps.

        Parameters
        ----------
        err
            Output errors, rad: (T, R, 2) for T steps of R rigs, or (R, 2) for one step.
        u_d
            Commanded voltages, V, the same shape.
        tau
            Voltages applied during each of those periods, V, the same shape; rows that are
            not finite (unknown) are skipped by the tau figures.
        rigs
            The R rig indices (default all ``n_rigs``, in order).
        u_sent
            The commands the rig was sent (after the safety layer's clamp), V, the same shape;
            default ``u_d`` (nothing clamped).
        """
        err, u_d, tau = (np.asarray(a, dtype=float) for a in (err, u_d, tau))
        sent = u_d if u_sent is None else np.asarray(u_sent, dtype=float)
        if err.ndim == 2 and rigs is None:
            self._add_step(err, u_d, tau, sent)
            return
        if err.ndim == 2:
            err, u_d, tau, sent = err[None], u_d[None], tau[None], sent[None]
        r = slice(None) if rigs is None else rigs
        abs_err = np.abs(err)
        self.steps[r] += err.shape[0]
        self.breaches[r] += np.count_nonzero(np.any(abs_err >= self.k_a, axis=2), axis=0)
        self._sumsq[r] += np.sum(err * err, axis=0)
        self._max_err[r] = np.maximum(self._max_err[r], np.max(abs_err, axis=0))
        self._max_u[r] = np.maximum(self._max_u[r], np.max(np.abs(u_d), axis=0))
        self._saturated[r] += np.count_nonzero(sent != u_d, axis=0)
        ids = np.arange(self.steps.size)[r]
        if tau.shape[0] == 1:
            self._add_tau_step(tau[0], None if rigs is None else ids)
        else:
            for j, rig in enumerate(ids):
                self._add_tau_run(tau[:, j], int(rig))

    def _add_step(self, err: np.ndarray, u_d: np.ndarray, tau: np.ndarray,
                  sent: np.ndarray) -> None:
        """:meth:`add` of one step of every rig (a sweep's step), the same figures bit for
        bit on whole (R, 2) arrays, in place (no reduction over a length-1 step axis)."""
        if _metrics_kernel.AVAILABLE and _metrics_kernel.add_step(
                err, u_d, tau, sent, self.k_a, self.steps, self.breaches, self._sumsq,
                self._max_err, self._max_u, self._saturated, self._tv, self._prev_tau,
                self._has_tau, self._max_tau):
            return   # the compiled form of what follows (every rig's tau known and finite)
        abs_err = np.abs(err)
        self.steps += 1
        over = abs_err >= self.k_a
        if over.any():   # the per-rig reduction only when some rig breaches
            self.breaches += np.any(over, axis=1)
        self._sumsq += err * err
        np.maximum(self._max_err, abs_err, out=self._max_err)
        np.maximum(self._max_u, np.abs(u_d), out=self._max_u)
        self._saturated += sent != u_d
        self._add_tau_step(tau, None)

    def _add_tau_step(self, row: np.ndarray, ids: np.ndarray | None) -> None:
        """One period's applied voltages (R, 2) of the rigs ``ids`` (a sweep's step; None:
        every rig in order, then whole columns are updated, no gather and scatter)."""
        if ids is None and np.isfinite(row.sum()) and self._has_tau.all():
            # the common case (every rig, finite, after its first period): in place
            change = np.abs(row - self._prev_tau)
            self._tv += change
            self._prev_tau[...] = row
            np.maximum(self._max_tau, np.abs(row, out=change), out=self._max_tau)
            return
        ok = np.isfinite(row).all(axis=1)
        if ids is None:
            if ok.all():
                ids = slice(None)
            else:
                ids = np.flatnonzero(ok)
                row = row[ok]
        elif not ok.all():
            row, ids = row[ok], ids[ok]
        had = self._has_tau[ids]
        self._tv[ids] += np.where(had[:, None], np.abs(row - self._prev_tau[ids]), 0.0)
        self._prev_tau[ids] = row
        self._has_tau[ids] = True
        self._max_tau[ids] = np.maximum(self._max_tau[ids], np.abs(row))

    def _add_tau_run(self, col: np.ndarray, rig: int) -> None:
        """T periods' applied voltages (T, 2) of one rig (a whole run log)."""
        col = col[np.isfinite(col).all(axis=1)]
        if not col.size:
            return
        seq = np.concatenate([self._prev_tau[rig][None], col]) if self._has_tau[rig] else col
        self._tv[rig] += np.sum(np.abs(np.diff(seq, axis=0)), axis=0)
        self._prev_tau[rig] = col[-1]
        self._has_tau[rig] = True
        self._max_tau[rig] = np.maximum(self._max_tau[rig], np.max(np.abs(col), axis=0))

    def summary(self, rig: int, *, period: float, stopped_early: bool, stop_reason: str,
                breached: bool, wall_s: float) -> dict[str, Any]:
        """The figures of rig ``rig`` in the layout of :func:`twin.run.loop.summarize`.

        ``breached``: the run was stopped by a :class:`~controllers.errors.ConstraintBreach`.
        """
        n = int(self.steps[rig])

        def per_axis(x: np.ndarray) -> list[float]:
            return [float(v) for v in x]

        rms = np.sqrt(self._sumsq[rig] / n) if n else np.zeros(2)
        breaches = int(self.breaches[rig])
        if breached:
            breaches = max(breaches, 1)
        return {
            "duration_s": n * period,
            "steps": n,
            "k_a": per_axis(self.k_a),
            "rms_error_rad": per_axis(rms),
            "max_abs_error_rad": per_axis(self._max_err[rig]),
            "max_error_over_ka": per_axis(self._max_err[rig] / self.k_a),
            "constraint_breaches": breaches,
            "stopped_early": bool(stopped_early),
            "stop_reason": stop_reason,
            "input_total_variation": per_axis(self._tv[rig]),
            "max_abs_u_d": per_axis(self._max_u[rig]),
            "max_abs_tau": per_axis(self._max_tau[rig]),
            "saturated_fraction": per_axis(self._saturated[rig] / n if n else np.zeros(2)),
            "wall_s": float(wall_s),
        }
