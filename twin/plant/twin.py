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
from dataclasses import dataclass
from math import isfinite
from pathlib import Path

import mujoco
import numpy as np
from mujoco import mj_step

from twin.errors import NonFiniteCommand, SimulationUnstable, TimingError
from twin.plant.equations import rate_filter_gain
from twin.plant.glue import StepGlue, set_air_ctrl
from twin.plant.model_builder import ModelIndex, build_model, set_lock_angle
from twin.plant.params import HeliParams, resolve_params
from twin.plant.sensor import first_report, next_report
from twin.plant.voltages import voltage_pair

__all__ = ["Twin", "TwinState"]

log = logging.getLogger(__name__)

#: What :meth:`Twin.get_state` takes from MuJoCo: the integration state (time, qpos and
#: qvel of the rig and of the gear slack, ctrl, the solver's warm start, ...), everything
#: a step depends on, so that restoring it reproduces a trajectory bit for bit.
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class TwinState:
    """A snapshot of a :class:`Twin`: what :meth:`Twin.set_state` needs to continue exactly.

    Attributes
    ----------
    physics
        MuJoCo's integration state vector (``mjSTATE_INTEGRATION``), read-only; its
        ``qpos`` part holds the gear drivers and slack joints where backlash is on.
    tau, u_d
        Applied and commanded voltages of the last period [Vp, Vy], V.
    steps
        Control periods since the last reset.
    measured_angles, measured_rates
        The encoder view of [theta, psi] (rad) and of its rates (rad/s, filter state).
    """

    physics: np.ndarray
    tau: tuple[float, float]
    u_d: tuple[float, float]
    steps: int
    measured_angles: tuple[float, float]
    measured_rates: tuple[float, float]


class Twin:
    """MuJoCo twin of the 2-DOF helicopter.

    Parameters
    ----------
    params
        A preset name (``"paper"``, ``"quanser-heli"``), a TOML path or a
        :class:`~twin.plant.params.HeliParams`.
    backlash
        Model the input backlash of eq. (1) as gear slack (default ``True``).
    control_period
        Override of the preset's control period, s. It must be a whole multiple of the
        physics timestep, otherwise :class:`~twin.errors.TimingError` is raised.
    lock
        ``"yaw"`` or ``"pitch"`` clamps that axis (a joint equality) at the angle given to
        :meth:`reset`, as Quanser's identification procedure does; ``None`` (default):
        both axes free.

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
        lock: str | None = None,
    ) -> None:
        self.params = resolve_params(params)
        self.backlash = bool(backlash)
        self.lock = lock
        self.model = build_model(self.params, backlash=self.backlash, lock=lock)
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
        self.idx = idx = ModelIndex.of(self.model)
        vmax = self.params.voltage_limits
        #: the encoders' resolution (pitch, yaw), rad (0: exact); see twin.plant.sensor
        res = self.params.encoder_resolution
        self._resolution = (float(res[0]), float(res[1]))
        self._quantised = bool(np.any(res > 0))
        #: qpos, qpos, qvel, qvel addresses of [theta, psi, theta_dot, psi_dot]
        self._state_at = (*idx.qpos, *idx.dof)
        self._tachometers = bool(self.params.tachometers) and idx.spin is not None
        # Live views into MjData (MuJoCo never reallocates them). The step works on
        # memoryviews of them with the plain-int addresses of ``idx``: a memoryview's item is
        # a Python float, read and written without numpy's scalar machinery.
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._qpos_mv, self._qvel_mv = memoryview(d.qpos), memoryview(d.qvel)
        self._ctrl_mv = memoryview(d.ctrl)
        self._warn_number = d.warning.number
        self._warn_mv = memoryview(self._warn_number)   # the counters, read as Python ints
        self._vlim = (float(vmax[0]), float(vmax[1]))
        #: the follower's qpos addresses (drive, slack) per channel; None without backlash
        self._follower_at = (None if idx.drive is None
                             else (idx.drive[0], idx.slack[0], idx.drive[1], idx.slack[1]))
        #: the physical structure's glue before each physics step (twin.plant.glue: the
        #: follower clamped into the motors, the air ctrls), a call without arguments; None
        #: in the ideal structure, whose follower clamp is inline in step (cheaper than a call)
        self._glue = None if idx.spin is None else StepGlue(idx, vmax).rig(d)
        # encoder rates: finite difference through a first-order low-pass (the discrete
        # form of w s / (s + w)); gain 1 (no filter) where the preset gives no cutoff
        self._rate_gain = rate_filter_gain(self.params, self.control_period)
        self._tau = (0.0, 0.0)
        self._u_d = (0.0, 0.0)
        self._steps = 0
        #: the encoders' last report (theta, psi, theta_dot, psi_dot), rad and rad/s
        self._measured = (0.0, 0.0, 0.0, 0.0)
        self._remember_warnings([0] * len(self._warn_number))
        #: the failure a step raised, latched until reset() or set_state() (MuJoCo resets
        #: its data on a bad value: stepping on would silently restart the rig from zero)
        self._unstable: str | None = None
        #: what every step uses, fixed at construction and unpacked once per step
        self._plan = (self.model, d, self._qpos_mv, self._qvel_mv, self._ctrl_mv, idx.servo,
                      idx.motor, self._follower_at, self._glue, self._vlim, range(n), dt)
        #: MuJoCo's time, s, kept as a Python float: each mj_step adds the timestep to
        #: ``data.time`` and ``step`` adds the same float here, so ``sample`` need not read
        #: it through the binding (about 1 000 instructions); resynchronised wherever MuJoCo
        #: may set it otherwise (reset, set_state, a warning: MuJoCo resets on bad values)
        self._time = 0.0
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
        rotor_speed: np.ndarray | tuple[float, float] | None = None,
    ) -> np.ndarray:
        """Set the rig state (rad, rad/s) with the gear at rest; return ``state``.

        Parameters
        ----------
        tau
            Initial backlash output [Vp, Vy], V (default 0): the follower position.
        rotor_speed
            Initial rotor speeds [main, tail], rad/s (physical structure; default 0).
        """
        if self.lock == "yaw":
            psi_dot = 0.0
        elif self.lock == "pitch":
            theta_dot = 0.0
        set_lock_angle(self.model, self.lock, theta if self.lock == "pitch" else psi)
        mujoco.mj_resetData(self.model, self.data)
        d, idx = self.data, self.idx
        d.qpos[list(idx.qpos)] = (theta, psi)
        d.qvel[list(idx.dof)] = (theta_dot, psi_dot)
        tau0 = np.zeros(2) if tau is None else np.asarray(tau, dtype=float)
        if idx.drive is not None:
            d.qpos[list(idx.drive)] = tau0
            d.qpos[list(idx.slack)] = 0.0
        if idx.spin is not None:
            w = (0.0, 0.0) if rotor_speed is None else voltage_pair(rotor_speed)
            if not all(math.isfinite(v) for v in w):
                raise ValueError(f"non-finite rotor speed {list(w)}")
            d.qvel[list(idx.spin)] = w
            set_air_ctrl(idx, d.qvel, d.ctrl)
        elif rotor_speed is not None:
            raise ValueError("rotor_speed needs the physical structure (this twin is ideal)")
        vp, vy = self._vlim
        self._tau = (min(max(float(tau0[0]), -vp), vp), min(max(float(tau0[1]), -vy), vy))
        self._u_d = (0.0, 0.0)
        self._steps = 0
        mujoco.mj_forward(self.model, d)
        self._time = d.time
        self._unstable = None
        self._remember_warnings(self._warn_number.tolist())
        x = self.state
        theta, psi, theta_dot, psi_dot = x.tolist()
        rp, ry = self._resolution
        a0, r0 = first_report(theta, theta_dot, rp)
        a1, r1 = first_report(psi, psi_dot, ry)
        self._measured = (a0, a1, r0, r1)
        return x

    def step(self, u_d: np.ndarray | tuple[float, float]) -> None:
        """Apply the desired voltages ``u_d`` = [Vp, Vy] (V) for one control period.

        The new state is read from :attr:`state`, :attr:`measured` and :attr:`tau` (like
        dm_control's ``Physics.step``, nothing is built that the caller may not read).

        Raises
        ------
        NonFiniteCommand
            If ``u_d`` holds NaN or Inf (the state is left untouched).
        SimulationUnstable
            If MuJoCo warns or the state becomes non-finite.
        """
        # A float array of shape (2,) (what the loop and the laws send) without voltage_pair's
        # checks: its tolist() gives two Python floats, and anything else goes through it.
        try:
            u0, u1 = u_d.tolist()
        except (AttributeError, TypeError, ValueError):
            u0 = u1 = None
        if type(u0) is not float or type(u1) is not float:
            u0, u1 = voltage_pair(u_d)
        if not (isfinite(u0) and isfinite(u1)):
            raise NonFiniteCommand(f"non-finite command u_d={[u0, u1]}; state untouched")
        self._u_d = (u0, u1)
        m, d, qpos, qvel, ctrl, servo, motor, follower, glue, vlim, substeps, dt = self._plan
        if servo is not None:
            ctrl[servo[0]] = u0
            ctrl[servo[1]] = u1
        mp, my = motor
        vp, vy = vlim
        time = self._time
        if follower is None:
            # no gear: the command, clamped, for the whole period (mj_step leaves ctrl).
            # min(max(t, -v), v) as comparisons (the builtins' call costs more than the
            # step's other Python work): the same float, NaN included
            t0 = -vp if u0 < -vp else (vp if u0 > vp else u0)
            t1 = -vy if u1 < -vy else (vy if u1 > vy else u1)
            ctrl[mp] = t0
            ctrl[my] = t1
        if glue is not None:
            for _ in substeps:
                glue()   # the follower clamped into the motors, the air of the rotor speeds
                mj_step(m, d)
                time += dt   # what mj_step added to data.time
            if follower is not None:
                t0, t1 = ctrl[mp], ctrl[my]
        elif follower is not None:
            for _ in substeps:
                # The follower position (drive + slack) is the backlash output tau.
                t0 = qpos[follower[0]] + qpos[follower[1]]
                t1 = qpos[follower[2]] + qpos[follower[3]]
                t0 = -vp if t0 < -vp else (vp if t0 > vp else t0)
                t1 = -vy if t1 < -vy else (vy if t1 > vy else t1)
                ctrl[mp] = t0
                ctrl[my] = t1
                mj_step(m, d)
                time += dt
        else:
            for _ in substeps:
                mj_step(m, d)
                time += dt
        self._time = time
        self._tau = (t0, t1)
        self._steps += 1
        # _check inline (the common case: the warning counters unchanged, finite velocities).
        # The velocities suffice here: the positions were finite before the step (checked
        # then, or MuJoCo warns at its start), and a finite velocity integrates to finite
        # positions.
        if self._warn_mv != self._warn_seen or not isfinite(sum(qvel)):
            self._check()
        if self._quantised:
            self._update_measurement()

    # ------------------------------------------------------------------ compiled periods
    def compiled_plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """What a compiled loop (:mod:`twin.run.compiled`) needs to run :meth:`step`'s
        periods as it does: ``(ints, floats, warnings, warnings_seen)`` in the layout of
        :mod:`twin.run._compiled_kernel` (state addresses, servos, motors, follower, -1 where
        absent; substeps, quantised; the clamp, timestep, encoders' resolution, rate gain and
        period) and the live and seen warning counters (int32 views; the seen copy is the
        one :meth:`step` compares). None where it cannot: the physical structure (its glue),
        tachometers, or a failure latched since the last reset."""
        if self._glue is not None or self._tachometers or self._unstable is not None:
            return None
        consts = self.__dict__.get("_compiled_consts")
        if consts is None:   # fixed at construction: built once, read-only
            idx = self.idx
            servo = (-1, -1) if idx.servo is None else idx.servo
            follower = (-1, -1, -1, -1) if self._follower_at is None else self._follower_at
            ints = np.array((*self._state_at, *servo, *idx.motor, *follower, self.n_substeps,
                             int(self._quantised)), dtype=np.int64)
            floats = np.array((*self._vlim, self.model.opt.timestep, *self._resolution,
                               self._rate_gain, self.control_period), dtype=np.float64)
            ints.flags.writeable = floats.flags.writeable = False
            consts = self._compiled_consts = (ints, floats)
        return (*consts, self._warn_number, np.asarray(self._warn_seen))

    def compiled_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(state, steps)`` of the twin for a compiled loop: float64 [time, tau (2),
        u_d (2), the encoders' report (4)] and int64 [steps]; :meth:`commit_compiled` puts
        them back."""
        state = np.array((self._time, *self._tau, *self._u_d, *self._measured))
        return state, np.array((self._steps,), dtype=np.int64)

    def commit_compiled(self, state: np.ndarray, steps: np.ndarray) -> None:
        """Take a compiled loop's periods as this twin's own (the inverse of
        :meth:`compiled_state`: what :meth:`step` keeps in Python after its periods)."""
        time, tau0, tau1, ud0, ud1, m0, m1, m2, m3 = state[:9].tolist()
        self._time, self._tau, self._u_d = time, (tau0, tau1), (ud0, ud1)
        self._measured = (m0, m1, m2, m3)
        self._steps = int(steps[0])

    def check_failure(self) -> None:
        """The test :meth:`step` makes when MuJoCo's warning counters moved or a velocity is
        not finite (a compiled loop found so after :meth:`commit_compiled`): raises
        :class:`~twin.errors.SimulationUnstable` as :meth:`step` would."""
        self._check()

    def _update_measurement(self) -> None:
        """The encoders' report after a step (twin.plant.sensor, one channel at a time)."""
        qpos, qvel = self._qpos_mv, self._qvel_mv
        a, b, c, e = self._state_at
        rp, ry = self._resolution
        g, dt = self._rate_gain, self.control_period
        p0, p1, r0, r1 = self._measured
        a0, r0 = next_report(qpos[a], qvel[c], p0, r0, rp, g, dt)
        a1, r1 = next_report(qpos[b], qvel[e], p1, r1, ry, g, dt)
        self._measured = (a0, a1, r0, r1)

    def get_state(self) -> TwinState:
        """A snapshot of the whole twin (physics, gear slack, sensor filters, counters)."""
        physics = np.empty(mujoco.mj_stateSize(self.model, _MJ_STATE))
        mujoco.mj_getState(self.model, self.data, physics, _MJ_STATE)
        physics.flags.writeable = False
        theta, psi, theta_dot, psi_dot = self._measured
        return TwinState(physics=physics, tau=self._tau, u_d=self._u_d, steps=self._steps,
                         measured_angles=(theta, psi), measured_rates=(theta_dot, psi_dot))

    def set_state(self, state: TwinState) -> None:
        """Restore a snapshot of :meth:`get_state`; stepping then repeats the trajectory
        that followed it bit for bit.

        Raises
        ------
        ValueError
            If ``state`` comes from a twin of another structure (e.g. backlash on/off).
        """
        size = mujoco.mj_stateSize(self.model, _MJ_STATE)
        if np.shape(state.physics) != (size,):
            raise ValueError(
                f"state of {np.size(state.physics)} values does not fit this twin "
                f"({size} values, backlash={'on' if self.backlash else 'off'})")
        mujoco.mj_setState(self.model, self.data, np.array(state.physics, dtype=float),
                           _MJ_STATE)
        mujoco.mj_forward(self.model, self.data)
        self._time = self.data.time
        self._tau, self._u_d, self._steps = state.tau, state.u_d, state.steps
        self._measured = tuple(float(v) for v in state.measured_angles + state.measured_rates)
        self._unstable = None
        self._remember_warnings(self._warn_number.tolist())

    # ------------------------------------------------------------------ accessors
    def sample(self) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray,
                              np.ndarray | None]:
        """``(steps, time, state, measured, tau, measured_rotor_speed)`` in one call (what a
        rig's sample holds; the ``sim:`` rig reads it every control step), each array new."""
        qpos, qvel = self._qpos_mv, self._qvel_mv
        a, b, c, e = self._state_at
        true = np.array((qpos[a], qpos[b], qvel[c], qvel[e]))
        measured = np.array(self._measured) if self._quantised else true.copy()
        rotors = self.rotor_speed if self._tachometers else None
        return self._steps, self._time, true, measured, np.array(self._tau), rotors

    @property
    def state(self) -> np.ndarray:
        """True state [theta, psi, theta_dot, psi_dot], rad and rad/s."""
        qpos, qvel = self._qpos_mv, self._qvel_mv
        a, b, c, e = self._state_at
        return np.array((qpos[a], qpos[b], qvel[c], qvel[e]))

    @property
    def measured(self) -> np.ndarray:
        """Sensor view of the state, rad and rad/s (quantised where encoders exist)."""
        if not self._quantised:
            return self.state
        return np.array(self._measured)

    @property
    def tau(self) -> np.ndarray:
        """Voltages applied during the last period [Vp, Vy], V."""
        return np.array(self._tau)

    @property
    def u_d(self) -> np.ndarray:
        """Last commanded voltages [Vp, Vy], V."""
        return np.array(self._u_d)

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    @property
    def steps(self) -> int:
        """Control periods taken since the last reset."""
        return self._steps

    @property
    def rotor_speed(self) -> np.ndarray | None:
        """True rotor speeds [main, tail], rad/s (positive for positive voltage); None for
        the ideal structure, which has no rotors."""
        spin = self.idx.spin
        if spin is None:
            return None
        return np.array((self._qvel[spin[0]], self._qvel[spin[1]]))

    @property
    def measured_rotor_speed(self) -> np.ndarray | None:
        """Rotor speeds as the rig's tachometers report them, rad/s; None where the preset's
        rig has none (``rotor_speed_sensor``)."""
        return self.rotor_speed if self.params.tachometers else None

    @property
    def rotor_angle(self) -> np.ndarray | None:
        """Rotor spin angles [main, tail], rad (for the 3D view); None when ideal."""
        if self.idx.spin is None:
            return None
        m = self.model
        return np.array([self._qpos[m.jnt_qposadr[m.joint(f"{r}_spin").id]]
                         for r in ("main_rotor", "tail_rotor")])

    @property
    def gear_position(self) -> np.ndarray | None:
        """Gear-slack follower positions (= tau before saturation), V; None without backlash."""
        if self.idx.drive is None:
            return None
        return self.data.qpos[list(self.idx.drive)] + self.data.qpos[list(self.idx.slack)]

    # ------------------------------------------------------------------ internals
    def _remember_warnings(self, counts: list[int]) -> None:
        """Take ``counts`` as the warning counters seen: ``step`` compares MuJoCo's live ones
        with their copy (two memoryviews of int32: about 600 instructions fewer than a
        ``tolist`` and a list comparison)."""
        self._warning_counts = counts
        self._warn_seen = memoryview(np.array(counts, dtype=self._warn_number.dtype))

    def _check(self) -> None:
        self._time = self.data.time   # MuJoCo resets the data on a bad state or acceleration
        if self._unstable is not None:
            raise SimulationUnstable(f"{self._unstable}, and the twin was not reset since "
                                     "(reset() or set_state())")
        counts = self._warn_number.tolist()
        if counts != self._warning_counts:
            old = self._warning_counts
            new = [i for i, (c, o) in enumerate(zip(counts, old, strict=False)) if c > o]
            self._remember_warnings(counts)
            if new:
                names = [mujoco.mjtWarning(i).name for i in new]
                self._fail(f"MuJoCo warning(s) {names} at t={self.data.time:.6f} s")
        # A NaN/Inf anywhere makes the sum non-finite (MuJoCo also warns on bad qpos/qvel).
        if not math.isfinite(sum(self._qpos_mv) + sum(self._qvel_mv)):
            self._fail(f"non-finite state at t={self.data.time:.6f} s")

    def _fail(self, message: str) -> None:
        """Latch ``message`` and raise it: every later step raises until reset() or
        set_state(). MuJoCo has reset its data, and it counts a repeated warning as 1 again
        after its reset, so the counters alone would miss a second blow-up; a seen copy no
        counter can equal sends every later step through :meth:`_check` (no cost per step
        before a failure)."""
        self._unstable = message
        self._warn_seen = memoryview(np.full(len(self._warn_number), -1,
                                             dtype=self._warn_number.dtype))
        raise SimulationUnstable(message)
