"""Many rigs at once: the twin's plant stepped on MuJoCo's batch engine, ``mujoco.batch``.

:class:`BatchTwin` holds N rigs, each with its own parameter set (its own plant constants and
its own gear slack: kappa, B1, B2), and advances them one control period per
:meth:`BatchTwin.step`. The rigs live in one ``mujoco.batch.Batch``: their state rows are
bound as live (N, ...) arrays (``qpos``, ``qvel``, ``ctrl``), every rig runs on the model
:func:`~twin.plant.model_builder.build_model` compiles from its own parameters (the fields
that differ become per-simulation fields of the batch, copied from each rig's compiled model),
and MuJoCo's thread pool spreads the rigs over the cores.

Each physics substep does what :meth:`Twin.step <twin.plant.twin.Twin.step>` does for one
rig, on whole columns: the thrust motors' ``ctrl`` is the follower position (drive + slack,
clamped to the rig's voltage limits), the gear servos' ``ctrl`` is ``u_d`` and, in the
physical structure, :class:`~twin.plant.glue.StepGlue` sets the air terms; then
one ``Batch.step``. Where numba is installed, an ideal batch with gear slack does a whole
period's inputs and its end (``tau``, the state, the failure test) in one compiled pass each
(:mod:`twin.plant._batch_kernel`, the same floats as the numpy columns). The encoders'
reports come from :mod:`twin.plant.sensor`, as the single twin's do. ``mujoco.batch`` is
bit-identical to a loop of single ``MjData`` at any thread count, so each rig's trajectory
and reports equal a single :class:`~twin.plant.twin.Twin` run of its parameters bit for bit
(``tests/test_batch_twin.py``).

A rig whose physics fails (a MuJoCo warning or error, a non-finite state) is named in a
:class:`BatchUnstable` error; the other rigs have advanced normally, so a caller can drop the
failed rigs (``step(..., ids=...)``) and go on. The failure is latched, as
:class:`~twin.plant.twin.Twin` latches one: MuJoCo resets a rig's data on a bad value and counts
a repeated warning as 1 again, so the counters alone would miss the rig's next blow-up. A
failed rig is not stepped again, and every step that asks for it names it, until
``reset(ids=...)`` sets it anew. :func:`run_batch_closed_loop` closes the
loop with a vectorised controller such as :class:`controllers.BatchANNIBOCC`.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import isfinite
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from controllers.base import Reference
from twin.errors import NonFiniteCommand, SimulationUnstable, TimingError
from twin.plant import _batch_kernel
from twin.plant.equations import rate_filter_gain
from twin.plant.glue import StepGlue, plan_of, set_air_ctrl
from twin.plant.model_builder import ModelIndex, build_model
from twin.plant.params import HeliParams, resolve_params
from twin.plant.sensor import first_report, next_report

__all__ = ["BatchTwin", "BatchUnstable", "BatchResult", "batch_threads",
           "run_batch_closed_loop"]

log = logging.getLogger(__name__)

ParamsSpec = str | Path | HeliParams


class BatchUnstable(SimulationUnstable):
    """Some rigs of a batch raised a MuJoCo warning or went non-finite.

    Attributes
    ----------
    rigs
        Sorted indices of the failed rigs; every other rig stepped normally.
    reasons
        One message per failed rig, in the order of ``rigs``.
    """

    def __init__(self, rigs: np.ndarray, reasons: Sequence[str]) -> None:
        self.rigs = np.asarray(rigs, dtype=int)
        self.reasons = tuple(reasons)
        shown = "; ".join(f"rig {r}: {m}" for r, m in zip(self.rigs[:3], self.reasons[:3],
                                                           strict=False))
        more = f" (+{len(self.rigs) - 3} more)" if len(self.rigs) > 3 else ""
        super().__init__(f"{len(self.rigs)} rig(s) unstable: {shown}{more}")


def _rig_params(params: ParamsSpec | Sequence[ParamsSpec], n_rigs: int | None
                ) -> tuple[HeliParams, ...]:
    """One :class:`HeliParams` per rig from a shared spec or a per-rig sequence."""
    if isinstance(params, (str, Path, HeliParams)):
        n = 1 if n_rigs is None else int(n_rigs)
        if n < 1:
            raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
        return (resolve_params(params),) * n
    rigs = tuple(resolve_params(p) for p in params)
    if not rigs:
        raise ValueError("need at least one rig's parameters")
    if n_rigs is not None and int(n_rigs) != len(rigs):
        raise ValueError(f"n_rigs={n_rigs} but {len(rigs)} parameter sets were given")
    return rigs


def _model_field(model: mujoco.MjModel, name: str) -> np.ndarray:
    if name.startswith("opt."):
        return np.asarray(getattr(model.opt, name[4:]))
    return getattr(model, name)


def _differs(base: object, values: Sequence[object]) -> bool:
    """True if any of ``values`` is not ``np.array_equal`` to ``base``: one comparison of the
    stacked values (the models of a batch share their shapes), not one call per model."""
    b = np.asarray(base)
    try:
        stacked = np.stack([np.asarray(v) for v in values])
    except ValueError:   # shapes differ between the models
        return any(not np.array_equal(b, v) for v in values)
    return stacked.shape[1:] != b.shape or not bool((stacked == b).all())


def _per_rig_models(batch: mjbatch.Batch, models: Sequence[mujoco.MjModel]) -> None:
    """Run rig ``i`` of ``batch`` on ``models[i]`` (compiled from one spec).

    The model fields that differ between the models (masses, inertias, gear-slack ranges and
    servo gains, the constants MuJoCo derives from them, ...) are expanded to per-rig values
    copied from each compiled model, so every rig runs on exactly its model; this keeps one
    model in the batch's cache, about twice as fast as ``set_models`` with hundreds of
    distinct models. A difference in a field ``mujoco.batch`` cannot expand falls back to
    ``set_models``.
    """
    base = batch.model
    distinct = list({id(m): m for m in models}.values())
    fields = sorted(name for name in mjbatch.MODEL_FIELDS
                    if _differs(_model_field(base, name), [_model_field(m, name)
                                                           for m in distinct]))
    others = [name for name in dir(base) if not name.startswith("_")
              and name not in mjbatch.MODEL_FIELDS
              and isinstance(getattr(base, name, None), np.ndarray)
              and _differs(getattr(base, name), [getattr(m, name) for m in distinct])]
    if others:
        log.info("per-rig models differ in %s: set_models", others)
        batch.set_models(list(models))
        return
    for name in fields:
        rows = batch.expand(name)
        for i, m in enumerate(models):
            rows[i] = _model_field(m, name)


def batch_threads(nthread: int | None) -> int:
    """The threads of a batch, the caller's included, for ``nthread`` as
    :class:`BatchTwin` takes it (``None``: the number of CPUs; 0: the calling thread)."""
    return (os.cpu_count() or 1) if nthread is None else max(1, int(nthread))


class BatchTwin:
    """N rigs, each with its own parameters, stepped together on ``mujoco.batch``.

    Parameters
    ----------
    params
        Preset name, TOML path or :class:`~twin.plant.params.HeliParams` shared by all rigs,
        or a sequence of them, one per rig (plant constants, backlash and limits may differ;
        the control period and physics timestep must be the same).
    n_rigs
        Number of rigs N (default: the length of a ``params`` sequence, else 1).
    backlash
        Model the gear slack (default ``True``).
    control_period
        Override of the preset's control period, s (whole multiple of the timestep).
    nthread
        Threads of MuJoCo's batch pool, the caller's included; ``None`` = the number of
        CPUs, 0 = the calling thread only.

    Notes
    -----
    ``state`` is (N, 4) [theta, psi, theta_dot, psi_dot] (rad, rad/s), the true state;
    ``measured`` is what each rig's encoders report (as :attr:`Twin.measured
    <twin.plant.twin.Twin.measured>`); ``tau`` is (N, 2), the voltages applied during the
    last period, V.
    """

    def __init__(self, params: ParamsSpec | Sequence[ParamsSpec] = "paper",
                 n_rigs: int | None = None, *, backlash: bool = True,
                 control_period: float | None = None, nthread: int | None = None) -> None:
        rigs = _rig_params(params, n_rigs)
        self.rig_params = rigs
        self.params = rigs[0]
        self.n_rigs = len(rigs)
        self.backlash = bool(backlash)
        structures = {p.structure for p in rigs}
        if len(structures) > 1:
            raise ValueError(f"a batch runs one plant structure, got {sorted(structures)}")
        models: dict[HeliParams, mujoco.MjModel] = {}
        for p in rigs:
            if p not in models:
                models[p] = build_model(p, backlash=self.backlash)
        self.model = models[self.params]
        dt = self.model.opt.timestep
        for p, m in models.items():
            if m.opt.timestep != dt:
                raise TimingError(f"rig parameters {p.name!r} have physics timestep "
                                  f"{m.opt.timestep!r} s, the batch has {dt!r} s")
        period = self.params.control_period if control_period is None else control_period
        n = round(period / dt)
        if n < 1 or not math.isclose(n * dt, period, rel_tol=1e-9, abs_tol=1e-12):
            raise TimingError(f"control period {period!r} s is not a whole multiple of the "
                              f"physics timestep {dt!r} s")
        self.n_substeps = n
        self.control_period = n * dt
        self.idx = ModelIndex.of(self.model)
        self.nthread = batch_threads(nthread)
        self._batch = mjbatch.Batch(self.model, self.n_rigs, self.nthread)
        if len(models) > 1:
            _per_rig_models(self._batch, [models[p] for p in rigs])
        b = self._batch
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._time = b.bind("time")
        self.nstate = b.nstate
        idx = self.idx
        # Column views of the bound rows (live: MuJoCo reads and writes them in place).
        self._x_cols = (self._qpos[:, idx.qpos[0]], self._qpos[:, idx.qpos[1]],
                        self._qvel[:, idx.dof[0]], self._qvel[:, idx.dof[1]])
        self._motor_cols = tuple(self._ctrl[:, int(i)] for i in idx.motor)
        self._servo_cols = (None if idx.servo is None
                            else tuple(self._ctrl[:, int(i)] for i in idx.servo))
        # The rotor speeds (physical structure), whose air forces set_air_ctrl sets before
        # every physics step, as Twin.step does.
        self._spin_cols = (None if idx.spin is None
                           else tuple(self._qvel[:, int(i)] for i in idx.spin))
        self._follower = (None if idx.drive is None else
                          tuple((self._qpos[:, int(d)], self._qpos[:, int(s)])
                                for d, s in zip(idx.drive, idx.slack, strict=True)))
        vmax = np.array([p.voltage_limits for p in rigs])          # (N, 2)
        self._vmax = vmax
        self._vmin = -vmax
        #: per channel, the (lowest, highest) voltage of every rig as contiguous columns
        self._vlim_cols = tuple((np.ascontiguousarray(self._vmin[:, ch]),
                                 np.ascontiguousarray(vmax[:, ch])) for ch in (0, 1))
        #: the physical structure's glue before each physics step (twin.plant.glue, as in
        #: Twin.step): the follower clamped into the motors, the air ctrls; None when ideal
        self._glue = None if idx.spin is None else StepGlue(idx, vmax)
        self._ends = _compiled_ends(idx, vmax)
        # the sensor model's constants (twin.plant.sensor): (N, 2) resolution, 0 = exact;
        # (N, 1) rate filter gain
        self._res = np.array([p.encoder_resolution for p in rigs])
        self._quantised = bool(np.any(self._res > 0))
        self._rate_gain = np.array([rate_filter_gain(p, self.control_period)
                                    for p in rigs])[:, None]
        self._tau = np.zeros((self.n_rigs, 2))
        self._scratch = np.empty(self.n_rigs)
        #: (N, 4) the encoders' last report [theta, psi, theta_dot, psi_dot]
        self._measured = np.zeros((self.n_rigs, 4))
        self._warnings = np.zeros_like(b.warning[..., 1])
        #: the failure of each failed rig, latched until that rig is reset (rig -> message)
        self._latched: dict[int, str] = {}
        #: the latched rigs, sorted (None while no rig has failed: the common case's test)
        self._held: np.ndarray | None = None
        self.steps = 0
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Release nothing: the batch's threads end with the object (kept for ``with``)."""

    def __enter__(self) -> BatchTwin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self, states: np.ndarray | None = None, *,
              tau: np.ndarray | None = None, ids: np.ndarray | None = None) -> np.ndarray:
        """Set every rig (or the rigs ``ids``) to ``states``, gear at rest; return ``state``.

        Parameters
        ----------
        states
            (n, 4) or (4,) [theta, psi, theta_dot, psi_dot], rad and rad/s; default 0.
        tau
            Initial backlash outputs (n, 2) or (2,), V (the followers' positions); default 0.
        ids
            Indices of the n rigs to reset (default all N); the others keep their state, and
            ``steps`` counts on.

        Raises ``ValueError`` on a non-finite state (MuJoCo would silently reset that rig).
        As :meth:`Twin.reset <twin.plant.twin.Twin.reset>` for each rig.
        """
        b, idx = self._batch, self.idx
        sel = (np.arange(self.n_rigs, dtype=np.int32) if ids is None
               else np.asarray(ids, dtype=np.int32).reshape(-1))
        n = sel.size
        if states is not None:
            x = np.broadcast_to(np.asarray(states, dtype=float), (n, 4))
            if not np.isfinite(x).all():
                raise ValueError("non-finite initial state")
        b.reset(ids=None if ids is None else sel, stage=mujoco.mjtStage.mjSTAGE_NONE)
        if states is not None:
            for col, values in zip(self._x_cols, x.T, strict=True):
                col[sel] = values
        tau0 = np.zeros((n, 2)) if tau is None else np.broadcast_to(
            np.asarray(tau, dtype=float), (n, 2))
        if idx.drive is not None:
            self._qpos[np.ix_(sel, idx.drive)] = tau0
            self._qpos[np.ix_(sel, idx.slack)] = 0.0
        if idx.spin is not None:          # the air ctrls of the reset state, as Twin.reset
            ctrl = self._ctrl[sel]
            set_air_ctrl(idx, self._qvel[sel], ctrl)
            self._ctrl[sel] = ctrl
        b.forward(ids=None if ids is None else sel)
        self._tau[sel] = np.clip(tau0, self._vmin[sel], self._vmax[sel])
        self._warnings[sel] = b.warning[..., 1][sel]
        if self._held is not None:      # the reset rigs are set anew: their failure is over
            for r in sel.tolist():
                self._latched.pop(r, None)
            self._held = (np.array(sorted(self._latched), dtype=np.int32) if self._latched
                          else None)
        if ids is None:
            self.steps = 0
        x = self.state
        angles, rates = first_report(x[sel, :2], x[sel, 2:], self._res[sel])
        self._measured[sel] = np.concatenate((angles, rates), axis=1)
        return x

    # ------------------------------------------------------------------ stepping
    def step(self, u_d: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Apply desired voltages ``u_d`` (N, 2), V, for one control period; return ``state``.

        Parameters
        ----------
        u_d
            Commands of every rig, (N, 2), V.
        ids
            Sorted indices of the rigs to advance (default all); the others keep their state
            (their rows of ``u_d`` are ignored).

        Raises
        ------
        ValueError
            Wrong shape.
        NonFiniteCommand
            A non-finite command among the stepped rigs (no rig is stepped).
        BatchUnstable
            Rigs whose state went non-finite or that raised a MuJoCo warning or error; every
            other rig has advanced normally. The failure is latched: a failed rig is not
            stepped again (its state is what MuJoCo's reset left), and it is named at every
            step that asks for it until ``reset(ids=...)`` sets it anew.
        """
        u = np.asarray(u_d, dtype=float)
        if u.shape != (self.n_rigs, 2):
            raise ValueError(f"u_d must have shape ({self.n_rigs}, 2), got {u.shape}")
        sel = None if ids is None else np.asarray(ids, dtype=np.int32)
        given = u if sel is None else u[sel]
        # a finite sum is the common case; otherwise the elementwise test decides (a sum of
        # finite commands may overflow)
        if not (isfinite(given.sum()) or np.isfinite(given).all()):
            raise NonFiniteCommand("non-finite command u_d; state untouched")
        if sel is not None and sel.size == self.n_rigs:
            sel = None
        asked, held = sel, self._held
        if held is not None:     # latched rigs stay where their failure left them
            want = np.arange(self.n_rigs, dtype=np.int32) if sel is None else sel
            sel = want[~np.isin(want, held)]
        whole = False
        if sel is None:
            whole = self._advance_all(u)
        elif sel.size:
            self._advance_some(u, sel)
        self.steps += 1
        if whole:       # the compiled end: tau, the state and the failure test in one pass
            x = np.empty((self.n_rigs, 4))
            if not _batch_kernel.period_end(self._qpos, self._qvel, self._ctrl,
                                            *self._ends[3:], self._batch.warning,
                                            self._warnings, self._tau, x):
                self._failures(None)
        else:
            self._failures(sel)
            x = self.state
        if self._quantised:
            rows = slice(None) if sel is None else sel
            last = self._measured[rows]
            angles, rates = next_report(x[rows, :2], x[rows, 2:], last[:, :2], last[:, 2:],
                                        self._res[rows], self._rate_gain[rows],
                                        self.control_period)
            self._measured[rows] = np.concatenate((angles, rates), axis=1)
        if self._held is not None:
            self._raise_latched(asked, held)
        return x

    def _raise_latched(self, want: np.ndarray | None, before: np.ndarray | None) -> None:
        """Raise :class:`BatchUnstable` for the latched rigs among ``want`` (None: all), if
        any; those already latched before this step (``before``) say so."""
        held = self._held if want is None else self._held[np.isin(self._held, want)]
        if not held.size:
            return
        old = set() if before is None else set(before.tolist())
        reasons = [self._latched[r] if r not in old else
                   f"{self._latched[r]}, and the rig was not reset since (reset(ids=...))"
                   for r in held.tolist()]
        raise BatchUnstable(held, reasons)

    def _latch(self, rigs: Sequence[int], reasons: Sequence[str]) -> None:
        """Latch the failures of ``rigs`` until each is reset."""
        for r, why in zip(rigs, reasons, strict=True):
            self._latched.setdefault(int(r), why)
        self._held = np.array(sorted(self._latched), dtype=np.int32)

    def _advance_all(self, u: np.ndarray) -> bool:
        """One control period for every rig, on whole columns (no fancy indexing); True if
        every rig stepped it on the compiled path, ``tau`` left to its end."""
        if self._ends is not None:
            return self._advance_all_compiled(u)
        tmp = self._scratch
        if self._servo_cols is not None:
            self._servo_cols[0][:] = u[:, 0]
            self._servo_cols[1][:] = u[:, 1]
        glue = self._glue
        clamp = (0, 1) if glue is None or self._follower is None else ()  # else glue clamps
        for k in range(self.n_substeps):
            for ch in clamp:
                lo, hi = self._vlim_cols[ch]
                if self._follower is not None:
                    drive, slack = self._follower[ch]
                    np.add(drive, slack, out=tmp)
                    np.maximum(tmp, lo, out=tmp)
                else:
                    np.maximum(u[:, ch], lo, out=tmp)
                # np.clip's floats (NaN included) as maximum then minimum, straight into the
                # motor's ctrl column
                np.minimum(tmp, hi, out=self._motor_cols[ch])
            if glue is not None:
                glue(self._qpos, self._qvel, self._ctrl)
            live = self._step_batch(None)
            if live is not None:    # MuJoCo rejected rigs: the rest of the period without them
                for ch in (0, 1):
                    self._tau[live, ch] = self._motor_cols[ch][live]
                if k + 1 < self.n_substeps:
                    self._advance_some(u, live, self.n_substeps - k - 1)
                return
        for ch in (0, 1):      # tau: what the motors applied in the last substep
            self._tau[:, ch] = self._motor_cols[ch]
        return False

    def _advance_all_compiled(self, u: np.ndarray) -> bool:
        """:meth:`_advance_all` with each substep's inputs in one compiled pass
        (:func:`~twin.plant._batch_kernel.period_start`: the servos and every motor's
        clamped follower, then the followers alone); False if MuJoCo rejected rigs (then
        ``tau`` is written here)."""
        servo, lim, plan = self._ends[:3]
        for k in range(self.n_substeps):
            if k == 0:
                _batch_kernel.period_start(u, servo, self._qpos, self._qvel, self._ctrl, lim,
                                           plan)
            else:
                _batch_kernel.follow(self._qpos, self._qvel, self._ctrl, lim, plan)
            live = self._step_batch(None)
            if live is not None:    # as in _advance_all
                for ch in (0, 1):
                    self._tau[live, ch] = self._motor_cols[ch][live]
                if k + 1 < self.n_substeps:
                    self._advance_some(u, live, self.n_substeps - k - 1)
                return False
        return True

    def _advance_some(self, u: np.ndarray, sel: np.ndarray, substeps: int | None = None
                      ) -> None:
        """:meth:`_advance_all` for the rigs ``sel`` only (``substeps`` physics steps, default
        the whole period)."""
        idx, qpos, ctrl = self.idx, self._qpos, self._ctrl
        if idx.servo is not None:
            ctrl[np.ix_(sel, idx.servo)] = u[sel]
        vmin, vmax = self._vmin[sel], self._vmax[sel]
        live = sel
        for _ in range(self.n_substeps if substeps is None else substeps):
            if idx.drive is not None:
                t = qpos[np.ix_(live, idx.drive)] + qpos[np.ix_(live, idx.slack)]
            else:
                t = u[live]
            keep = np.isin(sel, live)
            t = np.clip(t, vmin[keep], vmax[keep])
            self._tau[live] = t
            ctrl[np.ix_(live, idx.motor)] = t
            if idx.spin is not None:
                rows = ctrl[live]
                set_air_ctrl(idx, self._qvel[live], rows)
                ctrl[live] = rows
            live = self._step_batch(live)

    def _step_batch(self, ids: np.ndarray | None) -> np.ndarray | None:
        """One ``Batch.step``; rigs MuJoCo rejects keep their state, are latched (with the
        error, which the next call overwrites) and leave ``ids``."""
        try:
            self._batch.step(ids)
        except mjbatch.SimulationError as exc:
            bad = np.asarray(exc.ids)
            log.warning("MuJoCo rejected %d rig(s): %s", bad.size, exc)
            self._latch(bad.tolist(), [f"MuJoCo error: {self._batch.error(int(r))}"
                                       for r in bad])
            base = np.arange(self.n_rigs) if ids is None else ids
            return base[~np.isin(base, bad)].astype(np.int32)
        return ids

    def _failures(self, sel: np.ndarray | None) -> None:
        """Latch the rigs (among ``sel``) with a new MuJoCo warning or a non-finite state
        (:meth:`_step_batch` latches MuJoCo's errors)."""
        b = self._batch
        warn = b.warning[..., 1]           # (N, mjNWARNING) of mjWarningStat.number
        # The common case, without a per-rig mask. The velocities suffice there (as in
        # Twin.step): the rest of the state was finite before the step (checked then, or
        # MuJoCo warns at its start), and finite velocities integrate to finite positions.
        if sel is None and (warn == self._warnings).all() and isfinite(self._qvel.sum()):
            return
        rows = slice(None) if sel is None else sel
        new = warn[rows] > self._warnings[rows]
        finite = np.isfinite(b.state[rows]).all(axis=1)
        bad_local = np.flatnonzero(new.any(axis=1) | ~finite)
        self._warnings[rows] = warn[rows]
        if not bad_local.size:
            return
        rigs = bad_local if sel is None else sel[bad_local]
        reasons = []
        for r, local in zip(rigs, bad_local, strict=True):
            names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(new[local])]
            if names:
                reasons.append(f"MuJoCo warning(s) {names} at t={self._time[r]:.6f} s")
            else:
                reasons.append(f"non-finite state at t={self._time[r]:.6f} s")
        self._latch(rigs.tolist(), reasons)

    # ------------------------------------------------------------------ accessors
    @property
    def state(self) -> np.ndarray:
        """True states (N, 4) [theta, psi, theta_dot, psi_dot], rad and rad/s (a new array)."""
        x = np.empty((self.n_rigs, 4))
        x[:, 0], x[:, 1], x[:, 2], x[:, 3] = self._x_cols   # column copies, not np.stack
        return x

    @property
    def measured(self) -> np.ndarray:
        """Sensor view (N, 4), rad and rad/s: quantised angles and filtered encoder rates
        where a rig has encoders, else the true state (a new array)."""
        if not self._quantised:
            return self.state
        return self._measured.copy()

    @property
    def exact_sensors(self) -> bool:
        """True if every rig reports its true state (no encoder quantises): :attr:`measured`
        then equals :attr:`state`."""
        return not self._quantised

    @property
    def rotor_speed(self) -> np.ndarray | None:
        """(N, 2) true rotor speeds [main, tail], rad/s; None for the ideal structure."""
        if self._spin_cols is None:
            return None
        return np.stack(self._spin_cols, axis=1)

    @property
    def tau(self) -> np.ndarray:
        """Voltages applied during the last period (N, 2), V (a new array)."""
        return self._tau.copy()

    @property
    def time(self) -> float:
        """Simulation time of rig 0, s (see :attr:`times` when rigs are stepped apart)."""
        return float(self._time[0])

    def time_of(self, rig: int) -> float:
        """Simulation time of rig ``rig``, s (one float: no copy of :attr:`times`)."""
        return float(self._time[rig])

    @property
    def times(self) -> np.ndarray:
        """Simulation time of every rig (N,), s (a new array)."""
        return self._time.copy()


def _compiled_ends(idx: ModelIndex, vmax: np.ndarray) -> tuple[np.ndarray, ...] | None:
    """The arguments of :mod:`twin.plant._batch_kernel`'s ends for a batch of ``idx`` and
    the rigs' voltage limits ``vmax`` (N, 2), V: (servo columns, the glue's ``lim`` and
    ``plan``, motor columns, state columns in ``qpos`` and ``qvel``). None where they do
    not apply (numba absent, no gear slack, the physical structure's glue): the numpy
    path."""
    if not _batch_kernel.AVAILABLE or idx.spin is not None or idx.drive is None \
            or idx.servo is None:
        return None
    lim = np.ascontiguousarray(np.stack((-vmax[:, 0], vmax[:, 0], -vmax[:, 1], vmax[:, 1]),
                                        axis=1))
    cols = (idx.servo, idx.motor, idx.qpos, idx.dof)
    servo, motor, xq, xd = (np.array([int(c) for c in c_], dtype=np.int64) for c_ in cols)
    return servo, lim, np.array(plan_of(idx), dtype=np.int64), motor, xq, xd


@dataclass
class BatchResult:
    """Outcome of :func:`run_batch_closed_loop`.

    Attributes
    ----------
    t
        (T,) step times, s.
    state
        (T, N, 4) true states at those times (before each command), rad and rad/s.
    u_d
        (T, N, 2) commands, V.
    tau
        (T, N, 2) voltages applied during each period, V.
    wall_s
        Wall-clock time of the loop, s.
    """

    t: np.ndarray
    state: np.ndarray
    u_d: np.ndarray
    tau: np.ndarray
    wall_s: float


def run_batch_closed_loop(controller: Any, plant: BatchTwin,
                          reference: Callable[[float], Reference], duration: float, *,
                          record: bool = True) -> BatchResult:
    """Run a batch controller (states (N, 4) -> u_d (N, 2)) on a :class:`BatchTwin`.

    Parameters
    ----------
    controller
        E.g. :class:`controllers.BatchANNIBOCC` with ``n_rigs == plant.n_rigs``; ``reset()``
        is called first. Its errors (a constraint breach names the rig) propagate.
    plant
        The batch of rigs, stepped from its current state.
    reference
        ``t -> Reference`` shared by every rig.
    duration
        Run length, s (``round(duration / period)`` steps).
    record
        Keep the trajectories (default); ``False`` keeps only the last row (benchmarks).
    """
    n_steps = max(1, int(round(duration / plant.control_period)))
    rows = n_steps if record else 1
    n = plant.n_rigs
    t_log = np.zeros(rows)
    x_log = np.zeros((rows, n, 4))
    u_log = np.zeros((rows, n, 2))
    tau_log = np.zeros((rows, n, 2))
    controller.reset()
    t0 = plant.time
    wall0 = time.perf_counter()
    for k in range(n_steps):
        t = plant.time - t0
        x = plant.state
        out = controller.compute(t, x, reference(t))
        plant.step(out.u_d)
        r = k if record else 0
        t_log[r] = t
        x_log[r] = x
        u_log[r] = out.u_d
        tau_log[r] = plant.tau
    return BatchResult(t_log, x_log, u_log, tau_log, time.perf_counter() - wall0)
