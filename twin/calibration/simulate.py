"""Output-error simulation of a log on the twin's own model, batched with ``mujoco.rollout``.

A fit evaluates the same log under many parameter sets (every finite-difference
perturbation of a Jacobian). Each set compiles the twin's MJCF through
:func:`~twin.plant.model_builder.build_model` (the very model :class:`~twin.plant.twin.Twin`
steps), and one ``mujoco.rollout`` call runs all of them on the machine's threads.

The ``physical`` structure sets its rotors' thrust and drag from the spin speed before every
physics step (``Twin.step``), which an open-loop rollout cannot do; its logs run on
``mujoco.batch`` instead (:meth:`LogSimulator._run_physical`), one physics step at a time with
exactly the twin's per-step rules, all parameter sets at once.

The twin's gear slack is a chain of its own, coupled to the rig only through the thrust
motors' ``ctrl`` (the twin copies the follower position tau into it before every physics
step). The chain never feels the rig, so a rollout reproduces :meth:`Twin.step
<twin.plant.twin.Twin.step>` in two open-loop passes: the first rolls out the gear under the
commanded voltages and reads tau; the second applies that tau (clamped to the voltage
limits, as the twin does) to the motors. Sets that share the backlash parameters share the
first pass.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from mujoco import rollout

from twin.calibration.logs import ExperimentLog
from twin.plant.batch import _per_rig_models
from twin.plant.model_builder import ModelIndex, build_model, set_lock_angle
from twin.plant.params import HeliParams

__all__ = ["LogSimulator"]

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: Angle (and rotor speed) reported for a parameter set whose physics failed, rad.
FAILED_ANGLE = 1e3


class LogSimulator:
    """Simulate one log under many parameter sets.

    Parameters
    ----------
    log
        The experiment (its commands, initial state and lock).
    backlash
        Simulate the gear slack (as ``Twin(backlash=...)``).
    nthread
        Rollout threads (default: the machine's CPU count).
    """

    def __init__(self, log: ExperimentLog, *, backlash: bool = True,
                 nthread: int | None = None) -> None:
        self.log = log
        self.backlash = bool(backlash)
        self.nthread = max(1, nthread or os.cpu_count() or 1)
        self._datas: list[mujoco.MjData] = []
        self._layout: tuple[ModelIndex, int, int] | None = None
        #: (K, N, 2) rotor speeds [main, tail] of the last :meth:`run` (physical structure)
        self.speeds: np.ndarray | None = None

    def params_for(self, params: HeliParams) -> HeliParams:
        """``params`` at the log's sample rate."""
        rate = 1.0 / self.log.period
        if abs(rate - params.control_rate_hz) <= 1e-9 * rate:
            return params
        return params.replace(control_rate_hz=rate)

    def _models(self, params: Sequence[HeliParams]) -> list[mujoco.MjModel]:
        models = []
        x0 = self.log.initial_state
        for p in params:
            m = build_model(self.params_for(p), backlash=self.backlash, lock=self.log.lock)
            set_lock_angle(m, self.log.lock, x0[0] if self.log.lock == "pitch" else x0[1])
            models.append(m)
        if len(self._datas) < self.nthread:
            self._datas = [mujoco.MjData(models[0]) for _ in range(self.nthread)]
            idx = ModelIndex.of(models[0])
            self._layout = (idx, 1, 1 + models[0].nq)   # FULLPHYSICS: time, qpos, qvel, ...
        return models

    def _initial_state(self, model: mujoco.MjModel) -> np.ndarray:
        """The twin's reset state (gear at rest, tau = 0) as a rollout state vector."""
        idx = self._layout[0]
        d = mujoco.MjData(model)
        x0 = self.log.initial_state
        d.qpos[list(idx.qpos)] = x0[:2]
        d.qvel[list(idx.dof)] = x0[2:]
        mujoco.mj_forward(model, d)
        state = np.empty(mujoco.mj_stateSize(model, _STATE))
        mujoco.mj_getState(model, d, state, _STATE)
        return state

    def run(self, params: Sequence[HeliParams]) -> np.ndarray:
        """Simulated angles for each parameter set.

        Returns
        -------
        numpy.ndarray
            (K, N, 2) [theta, psi] at the log's sample instants, rad: sample 0 is the
            log's initial state, sample k the state after the k-th command.
        """
        models = self._models(params)
        if getattr(params[0], "physical", False):
            return self._run_physical(params, models)
        idx, q0, _ = self._layout
        m0 = models[0]
        nsub = self.params_for(params[0]).physics_substeps
        log = self.log
        u = np.repeat(log.u, nsub, axis=0)                    # (N * nsub, 2) held commands
        nstep = len(u)
        init = np.stack([self._initial_state(m) for m in models])
        ctrl = np.zeros((len(models), nstep, m0.nu))
        if idx.servo is not None:
            ctrl[:, :, list(idx.servo)] = u
            tau = self._gear_tau(models, init, ctrl)
        else:
            tau = np.broadcast_to(u, (len(models), nstep, 2))
        vmax = np.stack([self.params_for(p).voltage_limits for p in params])[:, None, :]
        ctrl[:, :, list(idx.motor)] = np.clip(tau, -vmax, vmax)
        state, _ = rollout.rollout(models, self._datas, init, ctrl, persistent_pool=True)
        q = state[:, nsub - 1::nsub, q0 + np.array(idx.qpos)]  # after each command
        out = np.empty((len(models), log.n, 2))
        out[:, 0] = log.initial_state[:2]
        out[:, 1:] = q[:, :-1]
        return out

    def _run_physical(self, params: Sequence[HeliParams],
                      models: list[mujoco.MjModel]) -> np.ndarray:
        """:meth:`run` for the physical structure: every parameter set on one
        ``mujoco.batch``, stepped as :meth:`Twin.step <twin.plant.twin.Twin.step>` steps
        (gear servo, clamped follower into the motor, thrust and drag ctrl = w|w| of the
        spin speed before each physics step). A set whose physics fails (non-finite state)
        gets angles of :data:`FAILED_ANGLE` rad: a finite, huge residual."""
        idx = self._layout[0]
        log = self.log
        k_sets = len(models)
        nsub = self.params_for(params[0]).physics_substeps
        b = mjbatch.Batch(models[0], k_sets, self.nthread)
        if k_sets > 1:
            _per_rig_models(b, models)
        qpos, qvel, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        x0 = log.initial_state
        qpos[:, list(idx.qpos)] = x0[:2]
        qvel[:, list(idx.dof)] = x0[2:]
        w0 = np.nan_to_num(log.w[0], nan=0.0)
        qvel[:, list(idx.spin)] = w0
        if idx.drive is not None:
            qpos[:, list(idx.drive)] = 0.0
            qpos[:, list(idx.slack)] = 0.0
        b.forward()
        vmax = np.stack([self.params_for(p).voltage_limits for p in params])      # (K, 2)
        th, ps = qpos[:, idx.qpos[0]], qpos[:, idx.qpos[1]]
        spins = [qvel[:, i] for i in idx.spin]
        aero = [ctrl[:, i] for i in idx.aero]
        reverse = [ctrl[:, i] for i in idx.reverse]     # model_builder.set_air_ctrl's ctrls
        air = [ctrl[:, i] for i in idx.air]
        rates = [qvel[:, i] for i in idx.dof]
        motors = [ctrl[:, i] for i in idx.motor]
        servos = None if idx.servo is None else [ctrl[:, i] for i in idx.servo]
        follow = (None if idx.drive is None else
                  [(qpos[:, d], qpos[:, s]) for d, s in zip(idx.drive, idx.slack, strict=True)])
        out = np.empty((k_sets, log.n, 2))
        speeds = np.empty((k_sets, log.n, 2))
        out[:, 0] = x0[:2]
        speeds[:, 0] = w0
        tmp = np.empty(k_sets)
        u = log.u
        ids: np.ndarray | None = None          # the sets still running (None: all)
        failed = np.zeros(k_sets, dtype=bool)
        for k in range(log.n - 1):
            if servos is not None:
                servos[0][:] = u[k, 0]
                servos[1][:] = u[k, 1]
            for _ in range(nsub):
                for ch in (0, 1):
                    if follow is not None:
                        np.add(follow[ch][0], follow[ch][1], out=tmp)
                    else:
                        tmp[:] = u[k, ch]
                    np.clip(tmp, -vmax[:, ch], vmax[:, ch], out=motors[ch])
                    w = spins[ch]
                    np.multiply(w, np.abs(w), out=tmp)
                    aero[2 * ch][:] = tmp
                    aero[2 * ch + 1][:] = tmp
                    np.minimum(tmp, 0.0, out=reverse[ch])
                    np.multiply(rates[ch], np.abs(rates[ch]), out=air[ch])
                try:
                    b.step(ids)
                except mjbatch.SimulationError as exc:
                    failed[np.asarray(exc.ids, dtype=int)] = True
                    ids = np.flatnonzero(~failed).astype(np.int32)
            out[:, k + 1, 0] = th
            out[:, k + 1, 1] = ps
            speeds[:, k + 1, 0] = spins[0]
            speeds[:, k + 1, 1] = spins[1]
        bad = failed | ~(np.isfinite(out).all(axis=(1, 2)) & np.isfinite(speeds).all(axis=(1, 2)))
        out[bad] = FAILED_ANGLE
        speeds[bad] = FAILED_ANGLE
        self.speeds = speeds
        return out

    def _gear_tau(self, models: list[mujoco.MjModel], init: np.ndarray,
                  ctrl: np.ndarray) -> np.ndarray:
        """tau in force during each physics step: the follower position before it."""
        idx, q0, _ = self._layout
        keys = [tuple(np.round(m.actuator_gear[list(idx.servo), 0], 15)) +
                tuple(m.jnt_range[m.joint("pitch_gear_slack").id]) for m in models]
        groups: dict[tuple, list[int]] = {}
        for i, k in enumerate(keys):
            groups.setdefault(k, []).append(i)
        firsts = [g[0] for g in groups.values()]
        state, _ = rollout.rollout([models[i] for i in firsts], self._datas, init[firsts],
                                   ctrl[firsts], persistent_pool=True)
        follower = (state[:, :, q0 + np.array(idx.drive)]
                    + state[:, :, q0 + np.array(idx.slack)])
        tau = np.empty((len(models), ctrl.shape[1], 2))
        for j, members in enumerate(groups.values()):
            tau[members, 0] = 0.0                            # the gear starts at rest
            tau[members, 1:] = follower[j, :-1]
        return tau
