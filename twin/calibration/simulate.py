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
#: Fewest parameter sets for which a physical log's ``mujoco.batch`` takes a second thread,
#: and then only while the machine's load leaves a core idle (:func:`_physical_threads`).
PHYSICAL_THREAD_SETS = 8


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
    substeps
        Physics steps per log sample instead of the parameter set's own (a coarser
        simulation for a fit's first phase; None: the twin's).
    """

    def __init__(self, log: ExperimentLog, *, backlash: bool = True,
                 nthread: int | None = None, substeps: int | None = None) -> None:
        self.log = log
        self.backlash = bool(backlash)
        self.substeps = substeps
        self.nthread = max(1, nthread or os.cpu_count() or 1)
        self._datas: list[mujoco.MjData] = []
        self._layout: tuple[ModelIndex, int, int] | None = None
        #: (K, N, 2) rotor speeds [main, tail] of the last :meth:`run` (physical structure)
        self.speeds: np.ndarray | None = None

    def params_for(self, params: HeliParams) -> HeliParams:
        """``params`` at the log's sample rate (and :attr:`substeps`, if set)."""
        rate = 1.0 / self.log.period
        if self.substeps is not None and self.substeps != params.physics_substeps:
            params = params.replace(physics_substeps=self.substeps)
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
        gets angles of :data:`FAILED_ANGLE` rad: a finite, huge residual.

        The batch runs on one thread unless :func:`_physical_threads` finds a core idle:
        it steps once per physics step from Python, and on a loaded machine the hand-off
        to a second thread costs more than it saves (the shared 2-core machine at a load
        average of 11: 13 sets, 183 us per step on one thread against 583 us on two). The
        result is the same floats at any thread count."""
        idx = self._layout[0]
        log = self.log
        k_sets = len(models)
        nsub = self.params_for(params[0]).physics_substeps
        b = mjbatch.Batch(models[0], k_sets, _physical_threads(k_sets, self.nthread))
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
        lo = -vmax
        angles, spin, motor = list(idx.qpos), list(idx.spin), list(idx.motor)
        thrust, drag = [idx.aero[0], idx.aero[2]], [idx.aero[1], idx.aero[3]]
        reverse, air, rates = list(idx.reverse), list(idx.air), list(idx.dof)
        servo = None if idx.servo is None else list(idx.servo)
        drive = None if idx.drive is None else list(idx.drive)
        slack = None if idx.slack is None else list(idx.slack)
        out = np.empty((k_sets, log.n, 2))
        speeds = np.empty((k_sets, log.n, 2))
        out[:, 0] = x0[:2]
        speeds[:, 0] = w0
        tau = np.empty((k_sets, 2))
        w = np.empty((k_sets, 2))
        v = np.empty((k_sets, 2))
        aw = np.empty((k_sets, 2))
        u = log.u
        ids: np.ndarray | None = None          # the sets still running (None: all)
        failed = np.zeros(k_sets, dtype=bool)
        for k in range(log.n - 1):
            if servo is not None:
                ctrl[:, servo] = u[k]
            else:                               # no gear: the command itself, clamped
                np.maximum(u[k], lo, out=tau)
                np.minimum(tau, vmax, out=tau)
                ctrl[:, motor] = tau
            for _ in range(nsub):
                if drive is not None:           # the gear follower, clamped
                    np.add(qpos[:, drive], qpos[:, slack], out=tau)
                    np.maximum(tau, lo, out=tau)
                    np.minimum(tau, vmax, out=tau)
                    ctrl[:, motor] = tau
                # model_builder.set_air_ctrl's arithmetic on (K, 2) blocks: thrust and drag
                # w|w|, the reverse-thrust correction min(w|w|, 0), the beam's air q'|q'|
                np.take(qvel, spin, axis=1, out=w)
                np.abs(w, out=aw)
                np.multiply(w, aw, out=w)
                ctrl[:, thrust] = w
                ctrl[:, drag] = w
                ctrl[:, reverse] = np.minimum(w, 0.0, out=aw)
                np.take(qvel, rates, axis=1, out=v)
                np.abs(v, out=aw)
                np.multiply(v, aw, out=v)
                ctrl[:, air] = v
                try:
                    b.step(ids)
                except mjbatch.SimulationError as exc:
                    failed[np.asarray(exc.ids, dtype=int)] = True
                    ids = np.flatnonzero(~failed).astype(np.int32)
            np.take(qpos, angles, axis=1, out=out[:, k + 1])
            np.take(qvel, spin, axis=1, out=speeds[:, k + 1])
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


def _physical_threads(k_sets: int, nthread: int) -> int:
    """Threads for a physical batch of ``k_sets`` sets: 2 or more only for at least
    :data:`PHYSICAL_THREAD_SETS` sets while the 1-minute load average leaves a core idle."""
    if nthread < 2 or k_sets < PHYSICAL_THREAD_SETS:
        return 1
    try:
        load = os.getloadavg()[0]
    except OSError:             # not available on this platform
        return 1
    # the fit itself keeps one core busy (a load of 1): each further core with less than
    # 0.7 of load on it is idle
    idle = int((os.cpu_count() or 1) - max(load, 1.0) + 0.3)
    return max(1, min(nthread, 1 + idle))
