"""Many rigs at once: the twin's plant stepped in a batch with ``mujoco.rollout``.

:class:`BatchTwin` holds N copies of the rig's MuJoCo state (the same MJCF as
:class:`~twin.plant.twin.Twin`, gear-slack backlash included) and advances all of them one control
period per :meth:`BatchTwin.step`. Each physics substep is one ``Rollout.rollout`` call of
``nstep=1`` over the batch, with the thrust motors' ``ctrl`` copied from the follower
position (clamped to the voltage limits) and the gear servos' ``ctrl`` set to ``u_d``,
exactly as :meth:`Twin.step` does for one rig; MuJoCo's thread pool spreads the rigs over
the cores. :func:`run_batch_closed_loop` closes the loop with a vectorised controller such as
:class:`controllers.BatchANNIBOCC`.

Trajectories agree with single :class:`~twin.plant.twin.Twin` runs to round-off (measured about
1e-13 rad over 2 s of closed loop; ``tests/test_batch_twin.py`` holds them to 1e-9).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from controllers.base import Reference
from twin.errors import SimulationUnstable, TimingError
from twin.plant.model_builder import ModelIndex, build_model
from twin.plant.params import HeliParams, resolve_params

__all__ = ["BatchTwin", "BatchResult", "run_batch_closed_loop"]

log = logging.getLogger(__name__)

_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class BatchTwin:
    """N rigs of one parameter set, stepped together.

    Parameters
    ----------
    params
        Preset name, TOML path or :class:`~twin.plant.params.HeliParams` (shared by all rigs).
    n_rigs
        Number of rigs N.
    backlash
        Model the gear slack (default ``True``).
    control_period
        Override of the preset's control period, s (whole multiple of the timestep).
    nthread
        Threads of MuJoCo's rollout pool; ``None`` = the number of CPUs, 0 = calling thread.

    Notes
    -----
    ``state`` is (N, 4) [theta, psi, theta_dot, psi_dot] (rad, rad/s), the true state (no
    encoder quantisation); ``tau`` is (N, 2), the voltages applied during the last period, V.
    """

    def __init__(self, params: str | Path | HeliParams = "paper", n_rigs: int = 1, *,
                 backlash: bool = True, control_period: float | None = None,
                 nthread: int | None = None) -> None:
        if n_rigs < 1:
            raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
        self.params = resolve_params(params)
        self.n_rigs = int(n_rigs)
        self.model = build_model(self.params, backlash=backlash)
        dt = self.model.opt.timestep
        period = self.params.control_period if control_period is None else control_period
        n = round(period / dt)
        if n < 1 or not math.isclose(n * dt, period, rel_tol=1e-9, abs_tol=1e-12):
            raise TimingError(f"control period {period!r} s is not a whole multiple of the "
                              f"physics timestep {dt!r} s")
        self.n_substeps = n
        self.control_period = n * dt
        self.idx = ModelIndex.of(self.model)
        m = self.model
        self.nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
        self._pool = rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(m) for _ in range(max(self.nthread, 1))]
        self._models = [m] * self.n_rigs
        self.nstate = mujoco.mj_stateSize(m, _SPEC)
        self._state = np.zeros((self.n_rigs, self.nstate))
        self._next = np.zeros((self.n_rigs, 1, self.nstate))
        self._ctrl = np.zeros((self.n_rigs, 1, m.nu))
        # Column addresses in the FULLPHYSICS state vector [time, qpos, qvel, act, ...].
        q0, v0 = 1, 1 + m.nq
        self._cols = np.array([q0 + i for i in self.idx.qpos] + [v0 + i for i in self.idx.dof])
        self._drive = None if self.idx.drive is None else q0 + np.array(self.idx.drive)
        self._slack = None if self.idx.slack is None else q0 + np.array(self.idx.slack)
        self._vmax = self.params.voltage_limits
        self._tau = np.zeros((self.n_rigs, 2))
        self.steps = 0
        self.reset()

    def close(self) -> None:
        """Stop the rollout thread pool."""
        self._pool.close()

    def __enter__(self) -> BatchTwin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self, states: np.ndarray | None = None) -> np.ndarray:
        """Set every rig to ``states`` ((N, 4) or (4,), rad and rad/s; default 0), gear at rest."""
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        base = np.empty(self.nstate)
        mujoco.mj_getState(m, d, base, _SPEC)
        self._state[:] = base
        if states is not None:
            self._state[:, self._cols] = np.broadcast_to(np.asarray(states, dtype=float),
                                                         (self.n_rigs, 4))
        self._tau[:] = 0.0
        self.steps = 0
        return self.state

    @property
    def state(self) -> np.ndarray:
        """True states (N, 4) [theta, psi, theta_dot, psi_dot], rad and rad/s."""
        return self._state[:, self._cols]

    @property
    def tau(self) -> np.ndarray:
        """Voltages applied during the last period (N, 2), V."""
        return self._tau.copy()

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self._state[0, 0])

    def step(self, u_d: np.ndarray) -> np.ndarray:
        """Apply desired voltages ``u_d`` (N, 2), V, for one control period; return ``state``.

        Raises
        ------
        ValueError
            Wrong shape, or a non-finite command (the state is then left untouched).
        SimulationUnstable
            If a state becomes non-finite.
        """
        u = np.asarray(u_d, dtype=float)
        if u.shape != (self.n_rigs, 2):
            raise ValueError(f"u_d must have shape ({self.n_rigs}, 2), got {u.shape}")
        if not np.isfinite(u).all():
            raise ValueError("non-finite command u_d; state untouched")
        idx, ctrl, st = self.idx, self._ctrl[:, 0, :], self._state
        if idx.servo is not None:
            ctrl[:, idx.servo] = u
        tau = self._tau
        for _ in range(self.n_substeps):
            if self._drive is not None:
                np.add(st[:, self._drive], st[:, self._slack], out=tau)
            else:
                tau[:] = u
            np.clip(tau, -self._vmax, self._vmax, out=tau)
            ctrl[:, idx.motor] = tau
            self._pool.rollout(self._models, self._datas, st, self._ctrl, nstep=1,
                               state=self._next, skip_checks=True)
            st[:] = self._next[:, 0, :]
        self.steps += 1
        if not np.isfinite(st).all():
            raise SimulationUnstable(f"non-finite state in the batch at t={self.time:.6f} s")
        return self.state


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
        tau_log[r] = plant._tau
    return BatchResult(t_log, x_log, u_log, tau_log, time.perf_counter() - wall0)
