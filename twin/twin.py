"""The in-process digital twin: one MuJoCo model of the rig, stepped at the control rate.

Stepping follows dm_control's ``Physics``: named accessors, a whole number of physics
steps per control period, and new MuJoCo warnings or a non-finite state raise a typed
error (:class:`~twin.errors.SimulationUnstable`).

Backlash is mechanical gear slack in the MJCF. MuJoCo has no actuator whose input is
another joint's position, so before each physics step the twin copies the follower
position (tau) into the thrust motors' ``ctrl`` (clamped to the preset's voltage
limits). Because MuJoCo only changes ``qpos`` in the integration stage, this equals
reading the follower between ``mj_step1`` and ``mj_step2``.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import mujoco
import numpy as np

from twin.errors import NonFiniteCommand, SimulationUnstable, TimingError
from twin.model_builder import ModelIndex, build_model
from twin.params import HeliParams, resolve_params

__all__ = ["Twin"]

log = logging.getLogger(__name__)


class Twin:
    """MuJoCo twin of the 2-DOF helicopter.

    Parameters
    ----------
    params
        A preset name (``"paper"``, ``"quanser-heli"``), a TOML path or a
        :class:`~twin.params.HeliParams`.
    backlash
        Model the input backlash of eq. (1) as gear slack (default ``True``).
    control_period
        Override of the preset's control period, s. It must be a whole multiple of the
        physics timestep, otherwise :class:`~twin.errors.TimingError` is raised.

    Notes
    -----
    ``state`` is the true state [theta, psi, theta_dot, psi_dot] (rad, rad/s);
    ``measured`` is what the rig's encoders report (quantised where the preset has
    encoders; rates are finite differences of the quantised angles in that case);
    ``tau`` is the voltage actually applied during the last period (after backlash and
    saturation), V.
    """

    def __init__(
        self,
        params: str | Path | HeliParams = "paper",
        *,
        backlash: bool = True,
        control_period: float | None = None,
    ) -> None:
        self.params = resolve_params(params)
        self.backlash = bool(backlash)
        self.model = build_model(self.params, backlash=self.backlash)
        self.data = mujoco.MjData(self.model)
        dt = self.model.opt.timestep
        period = self.params.control_period if control_period is None else control_period
        n = round(period / dt)
        if n < 1 or not math.isclose(n * dt, period, rel_tol=1e-9, abs_tol=1e-12):
            raise TimingError(
                f"control period {period!r} s is not a whole multiple of the physics "
                f"timestep {dt!r} s")
        self.n_substeps = n
        self.control_period = n * dt
        self.idx = ModelIndex.of(self.model)
        self._vmax = self.params.voltage_limits
        self._res = self.params.encoder_resolution
        self._quantised = bool(np.any(self._res > 0))
        self._tau = np.zeros(2)
        self._u_d = np.zeros(2)
        self._steps = 0
        self._prev_meas_angles = np.zeros(2)
        self._warning_counts = np.zeros(len(self.data.warning), dtype=int)
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(
        self,
        theta: float = 0.0,
        psi: float = 0.0,
        theta_dot: float = 0.0,
        psi_dot: float = 0.0,
        *,
        tau: np.ndarray | None = None,
    ) -> np.ndarray:
        """Set the rig state (rad, rad/s) with the gear at rest; return ``state``.

        Parameters
        ----------
        tau
            Initial backlash output [Vp, Vy], V (default 0): the follower position.
        """
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self.idx.qpos] = (theta, psi)
        d.qvel[self.idx.dof] = (theta_dot, psi_dot)
        tau0 = np.zeros(2) if tau is None else np.asarray(tau, dtype=float)
        if self.idx.drive is not None:
            d.qpos[self.idx.drive] = tau0
            d.qpos[self.idx.slack] = 0.0
        self._tau = np.clip(tau0, -self._vmax, self._vmax)
        self._u_d = np.zeros(2)
        self._steps = 0
        mujoco.mj_forward(self.model, d)
        self._warning_counts = np.array([w.number for w in d.warning])
        self._prev_meas_angles = self._quantise(self.state[:2])
        self._meas_rates = np.where(self._res > 0, 0.0, self.state[2:])
        return self.state

    def step(self, u_d: np.ndarray | tuple[float, float]) -> np.ndarray:
        """Apply the desired voltages ``u_d`` = [Vp, Vy] (V) for one control period.

        Returns
        -------
        numpy.ndarray
            The new true state [theta, psi, theta_dot, psi_dot].

        Raises
        ------
        NonFiniteCommand
            If ``u_d`` holds NaN or Inf (the state is left untouched).
        SimulationUnstable
            If MuJoCo warns or the state becomes non-finite.
        """
        u = np.asarray(u_d, dtype=float).reshape(-1)
        if u.shape != (2,):
            raise ValueError(f"u_d must have 2 elements [Vp, Vy], got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise NonFiniteCommand(f"non-finite command u_d={u.tolist()}; state untouched")
        m, d, idx = self.model, self.data, self.idx
        self._u_d = u.copy()
        if idx.servo is not None:
            d.ctrl[idx.servo] = u
        tau = self._tau
        for _ in range(self.n_substeps):
            if idx.drive is not None:
                tau = d.qpos[idx.drive] + d.qpos[idx.slack]
            else:
                tau = u
            tau = np.clip(tau, -self._vmax, self._vmax)
            d.ctrl[idx.motor] = tau
            mujoco.mj_step(m, d)
        self._tau = np.array(tau, dtype=float)
        self._steps += 1
        self._check()
        self._update_measurement()
        return self.state

    # ------------------------------------------------------------------ accessors
    @property
    def state(self) -> np.ndarray:
        """True state [theta, psi, theta_dot, psi_dot], rad and rad/s."""
        d = self.data
        return np.concatenate((d.qpos[self.idx.qpos], d.qvel[self.idx.dof]))

    @property
    def measured(self) -> np.ndarray:
        """Sensor view of the state, rad and rad/s (quantised where encoders exist)."""
        if not self._quantised:
            return self.state
        return np.concatenate((self._prev_meas_angles, self._meas_rates))

    @property
    def tau(self) -> np.ndarray:
        """Voltages applied during the last period [Vp, Vy], V."""
        return self._tau.copy()

    @property
    def u_d(self) -> np.ndarray:
        """Last commanded voltages [Vp, Vy], V."""
        return self._u_d.copy()

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    @property
    def steps(self) -> int:
        """Control periods taken since the last reset."""
        return self._steps

    @property
    def gear_position(self) -> np.ndarray | None:
        """Gear-slack follower positions (= tau before saturation), V; None without backlash."""
        if self.idx.drive is None:
            return None
        return self.data.qpos[self.idx.drive] + self.data.qpos[self.idx.slack]

    # ------------------------------------------------------------------ internals
    def _quantise(self, angles: np.ndarray) -> np.ndarray:
        res = self._res
        return np.where(res > 0, np.round(angles / np.where(res > 0, res, 1.0)) * res, angles)

    def _update_measurement(self) -> None:
        if not self._quantised:
            return
        s = self.state
        q = self._quantise(s[:2])
        fd = (q - self._prev_meas_angles) / self.control_period
        self._meas_rates = np.where(self._res > 0, fd, s[2:])
        self._prev_meas_angles = q

    def _check(self) -> None:
        d = self.data
        counts = np.array([w.number for w in d.warning])
        new = np.flatnonzero(counts > self._warning_counts)
        if new.size:
            names = [mujoco.mjtWarning(i).name for i in new]
            self._warning_counts = counts
            raise SimulationUnstable(f"MuJoCo warning(s) {names} at t={d.time:.6f} s")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise SimulationUnstable(f"non-finite state at t={d.time:.6f} s")
