"""Output-error simulation of a log on the twin's own model, batched with ``mujoco.rollout``.

A fit evaluates the same log under many parameter sets (every finite-difference
perturbation of a Jacobian). Each set compiles the twin's MJCF through
:func:`~twin.plant.model_builder.build_model` (the very model :class:`~twin.plant.twin.Twin`
steps), and one ``mujoco.rollout`` call runs all of them on the machine's threads.

The ``physical`` structure sets its rotors' thrust and drag from the spin speed before every
physics step (``Twin.step``), which an open-loop rollout cannot do; its logs run on
``mujoco.batch`` instead (:meth:`LogSimulator._run_physical`), one physics step at a time with
exactly the twin's per-step rules, all parameter sets at once: where numba is installed, as
``Batch.rollout`` calls with the glue as MuJoCo's control callback (no Python step, the same
floats; :meth:`LogSimulator._run_rollout`), else stepped from Python. There only set 0 is compiled:
the other sets' values are written into the batch's per-set model fields of a compiled
template and ``mj_setConst`` derives the rest (:meth:`LogSimulator._physical_batch`), which
gives the compiled models' fields bit for bit at a fraction of a compile.

The twin's gear slack is a chain of its own, coupled to the rig only through the thrust
motors' ``ctrl`` (the twin copies the follower position tau into it before every physics
step). The chain never feels the rig, so a rollout reproduces :meth:`Twin.step
<twin.plant.twin.Twin.step>` in two open-loop passes: the first rolls out the gear under the
commanded voltages and reads tau; the second applies that tau (clamped to the voltage
limits, as the twin does) to the motors. Sets that share the backlash parameters share the
first pass.
"""

from __future__ import annotations

import dataclasses
import functools
import operator
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from mujoco import rollout

from twin.calibration.logs import ExperimentLog
from twin.plant.batch import _per_rig_models
from twin.plant.glue import AVAILABLE as GLUE_COMPILED
from twin.plant.glue import StepCallback, StepGlue
from twin.plant.model_builder import ROTORS, ModelIndex, build_model, set_lock_angle
from twin.plant.params import HeliParams

__all__ = ["LogSimulator", "rollout_threads_default"]

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: Angle (and rotor speed) reported for a parameter set whose physics failed, rad.
FAILED_ANGLE = 1e3
#: Fewest parameter sets for which a physical log's ``mujoco.batch`` takes the threads it is
#: given (``LogSimulator(physical_threads=...)``, default one: :func:`_physical_threads`).
PHYSICAL_THREAD_SETS = 8
#: Environment variable of the threads a physical log's ``Batch.rollout`` calls run on
#: (:func:`rollout_threads_default`; unset: the CPUs this process may run on).
THREADS_ENV = "HELI2DOF_FIT_THREADS"
#: Log samples per ``Batch.rollout`` call of a physical log (:meth:`LogSimulator._roll`):
#: its records (every set's qpos and qvel after each physics step) stay a few megabytes.
ROLLOUT_SAMPLES = 1024
#: Compiled templates a physical log simulator keeps (:meth:`LogSimulator._template`).
TEMPLATES_KEPT = 8
#: The ``HeliParams`` fields a physical log simulator writes into a compiled template's model
#: fields (:func:`write_physical_fields`) instead of compiling a model per parameter set;
#: any other field that differs makes another template (:func:`_template_key`).
WRITTEN: tuple[str, ...] = (
    "Jp", "Jy", "Dp", "Dy", "coulomb_pitch", "coulomb_yaw", "m", "L", "h",
    "beam_ixx", "beam_iyy", "beam_izz", "beam_tilt", "beam_drag_pitch", "beam_drag_yaw",
    "rotor_arm_pitch", "rotor_arm_yaw", "rotor_inertia_pitch", "rotor_inertia_yaw",
    "motor_gain_pitch", "motor_gain_yaw", "motor_emf_pitch", "motor_emf_yaw",
    "thrust_pitch", "thrust_yaw", "thrust_reverse_pitch", "thrust_reverse_yaw",
    "drag_pitch", "drag_yaw", "B1", "B2")
#: Below this size (m, rad) a centre-of-mass offset or a tilt may count as none to MuJoCo's
#: compiler (its ``body_sameframe``); such a set gets a template of its own.
_FRAME_BAND = 1e-5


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
    physical_threads
        Threads of a physical log's ``mujoco.batch`` stepped from Python (the path where
        numba is missing or a set reruns stepped; of at least
        :data:`PHYSICAL_THREAD_SETS` sets; the same floats at any count). One by default:
        that batch steps once per physics step from Python, and a second thread's wait
        for each step spins (a 2 501-sample log, 15 sets, load 9: 0.40 s of process CPU on
        one thread, 0.85 s on two), so that it costs process CPU even where a core is idle
        and it saves wall time (docs/calibration.md section 10).
    rollout_threads
        Threads of a physical log's ``Batch.rollout`` calls (the glue in MuJoCo's step,
        :meth:`_run_rollout`; at most one per parameter set, the same floats at any count).
        None: :func:`rollout_threads_default`, the CPUs this process may run on unless
        :data:`THREADS_ENV` says. Each thread rolls its sets through a whole chunk of the
        log (:data:`ROLLOUT_SAMPLES` samples) per hand-off, not a physics step.
    """

    def __init__(self, log: ExperimentLog, *, backlash: bool = True,
                 nthread: int | None = None, substeps: int | None = None,
                 physical_threads: int = 1, rollout_threads: int | None = None) -> None:
        self.log = log
        self.backlash = bool(backlash)
        self.substeps = substeps
        self.nthread = max(1, nthread or os.cpu_count() or 1)
        self.physical_threads = max(1, int(physical_threads))
        self.rollout_threads = (rollout_threads_default() if rollout_threads is None
                                else max(1, int(rollout_threads)))
        self._datas: list[mujoco.MjData] = []
        self._layout: tuple[ModelIndex, int, int] | None = None
        #: (K, N, 2) rotor speeds [main, tail] of the last :meth:`run` (physical structure)
        self.speeds: np.ndarray | None = None
        # physical structure: compiled templates by _template_key, and their addresses
        self._templates: dict[tuple, mujoco.MjModel] = {}
        self._addresses: _PhysicalAddresses | None = None
        # a physical log's controls for Batch.rollout (:meth:`_controls`): (key, array)
        self._control: tuple[tuple, np.ndarray] | None = None
        #: the physical glue's compiled loop (None: where numba is installed; False: the
        #: numpy path, the same floats)
        self.compiled_glue: bool | None = None
        #: a physical log runs as ``Batch.rollout`` calls, the glue in MuJoCo's step, where
        #: it can (:meth:`_rolls`); False: stepped from Python (the same floats)
        self.rollout = True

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
        if getattr(params[0], "physical", False):
            return self._run_physical(params)
        models = self._models(params)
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

    def _run_physical(self, params: Sequence[HeliParams]) -> np.ndarray:
        """:meth:`run` for the physical structure: every parameter set on one
        ``mujoco.batch``, stepped as :meth:`Twin.step <twin.plant.twin.Twin.step>` steps
        (gear servo, clamped follower into the motor, and
        :mod:`twin.plant.glue` before each physics step). A set whose
        physics fails (non-finite state) gets angles of :data:`FAILED_ANGLE` rad: a finite,
        huge residual.

        The batch runs on :attr:`physical_threads` threads (:func:`_physical_threads`; one
        by default): it steps once per physics step from Python, so that a second thread
        hands off and spins at every step (the shared 2-core machine at a load average of
        11: 13 sets, 183 us per step on one thread against 583 us on two). The result is
        the same floats at any thread count. The glue before each physics step is one call
        (:class:`~twin.plant.glue.StepGlue`)."""
        ps = [self.params_for(p) for p in params]
        if self._rolls(ps):
            return self._run_rollout(params, ps)
        if len(ps) == 1:
            return self._run_physical_one(params[0], ps[0])
        b = self._physical_batch(params, ps)
        idx = self._layout[0]
        log = self.log
        k_sets = len(params)
        nsub = ps[0].physics_substeps
        qpos, qvel, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        w0 = self._physical_reset(b)
        vmax = np.stack([p.voltage_limits for p in ps])                            # (K, 2)
        lo = -vmax
        # the per-sample reads and writes by basic slices where the addresses allow it (a
        # view, no index array built per call): the same values as the index lists
        angles, spin, motor = _index(idx.qpos), _index(idx.spin), _index(idx.motor)
        servo = None if idx.servo is None else _index(idx.servo)
        # the gear follower, clamped, into each motor, and the air ctrls: one call a step
        glue = StepGlue(idx, vmax, compiled=self.compiled_glue)
        out = np.empty((k_sets, log.n, 2))
        speeds = np.empty((k_sets, log.n, 2))
        out[:, 0] = log.initial_state[:2]
        speeds[:, 0] = w0
        tau = np.empty((k_sets, 2))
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
                glue(qpos, qvel, ctrl)
                try:
                    b.step(ids)
                except mjbatch.SimulationError as exc:
                    failed[np.asarray(exc.ids, dtype=int)] = True
                    ids = np.flatnonzero(~failed).astype(np.int32)
            out[:, k + 1] = qpos[:, angles]
            speeds[:, k + 1] = qvel[:, spin]
        bad = failed | ~(np.isfinite(out).all(axis=(1, 2)) & np.isfinite(speeds).all(axis=(1, 2)))
        out[bad] = FAILED_ANGLE
        speeds[bad] = FAILED_ANGLE
        self.speeds = speeds
        return out

    def _rolls(self, ps: Sequence[HeliParams]) -> bool:
        """The log runs as ``Batch.rollout`` calls with the glue in MuJoCo's step
        (:meth:`_run_rollout`): where numba is installed, the compiled glue is not turned
        off, every set has the same voltage limits and no other ``mjcb_control`` is
        installed."""
        if not (GLUE_COMPILED and self.rollout) or self.compiled_glue is False:
            return False
        vmax = (ps[0].v_max_pitch, ps[0].v_max_yaw)        # the voltage limits' fields
        return (all((p.v_max_pitch, p.v_max_yaw) == vmax for p in ps)
                and mujoco.get_mjcb_control() is None)

    def _run_rollout(self, params: Sequence[HeliParams],
                     ps: Sequence[HeliParams]) -> np.ndarray:
        """:meth:`_run_physical` without a Python step: the glue is MuJoCo's control
        callback (:class:`~twin.plant.glue.StepCallback`, the same floats as the glue
        before each step), and every set runs up to :data:`ROLLOUT_SAMPLES` log samples per
        ``Batch.rollout`` call, the commands as its controls (:meth:`_roll`). A rollout
        stops a set whose warning counters rise, where a step goes on (after MuJoCo's own
        reset, say): such a set runs again through the stepped path, so that every set gets
        the stepped path's floats. The batch runs on :attr:`rollout_threads` threads (at
        most one per set): ``mujoco.batch`` is bit-identical at any thread count, and the
        callback writes only the ``ctrl`` of the ``MjData`` each thread steps."""
        b = self._physical_batch(params, ps, min(self.rollout_threads, len(ps)))
        idx = self._layout[0]
        log, k_sets, nsub = self.log, len(ps), ps[0].physics_substeps
        w0 = self._physical_reset(b)
        out = np.empty((k_sets, log.n, 2))
        speeds = np.empty((k_sets, log.n, 2))
        out[:, 0], speeds[:, 0] = log.initial_state[:2], w0
        warned0 = b.warning[:, :, 1].copy()
        failed = self._roll(b, idx, ps, nsub, out, speeds)
        warned = np.flatnonzero((b.warning[:, :, 1] != warned0).any(axis=1) & ~failed)
        bad = failed | ~(np.isfinite(out).all(axis=(1, 2)) & np.isfinite(speeds).all(axis=(1, 2)))
        out[bad] = FAILED_ANGLE
        speeds[bad] = FAILED_ANGLE
        if len(warned):                      # the stepped path's floats for those sets
            self.rollout, rollout = False, self.rollout
            try:
                again = self._run_physical([params[i] for i in warned])
            finally:
                self.rollout = rollout
            out[warned], speeds[warned] = again, self.speeds
        self.speeds = speeds
        return out

    def _roll(self, b: mjbatch.Batch, idx: ModelIndex, ps: Sequence[HeliParams], nsub: int,
              out: np.ndarray, speeds: np.ndarray) -> np.ndarray:
        """Roll every set of ``b`` through the log (:meth:`_run_rollout`), writing the
        angles and rotor speeds after each sample into ``out`` and ``speeds``; returns the
        sets MuJoCo raised an error in (they stop there).

        Each ``Batch.rollout`` call advances the sets it runs by up to
        :data:`ROLLOUT_SAMPLES` samples, each set from where it stands, its own commands
        as its controls (:func:`_rollout_plan`): on a batch of two or more threads a call
        runs an even number of sets where more than one is left, the ones furthest
        behind, so that no thread idles while the other steps the odd set out (a
        ``mujoco.batch`` call returns when its last set is through). A set's floats do not
        depend on the calls it runs in: its state row is saved and loaded bit for bit
        between calls, as between the chunks of one set."""
        n = self.log.n - 1
        angles, spin = _index(idx.qpos), _index(idx.spin)
        control = self._controls(idx, ps[0].voltage_limits, nsub, b.model.nu)
        failed = np.zeros(len(ps), dtype=bool)
        done = np.zeros(len(ps), dtype=np.int64)          # samples each set has run
        spec = mujoco.mjtState.mjSTATE_CTRL
        buffers: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        with StepCallback(idx, ps[0].voltage_limits, mujoco.MjData(b.model)):
            while True:
                rows, count = _rollout_plan(done, failed, n, b.nthread)
                if not len(rows):
                    break
                starts = done[rows]
                nstep = count * nsub
                if (starts == starts[0]).all():           # every set at the same sample
                    s0 = int(starts[0]) * nsub
                    given = control[None, s0:s0 + nstep]
                else:
                    given = np.stack([control[s * nsub:s * nsub + nstep] for s in starts])
                rec = buffers.get((len(rows), nstep))
                if rec is None:
                    rec = buffers[len(rows), nstep] = {
                        k: np.empty((len(rows), nstep, w)) for k, w in
                        (("qpos", b.model.nq), ("qvel", b.model.nv))}
                try:
                    b.rollout(nstep, control=given, control_spec=spec,
                              record=("qpos", "qvel"), ids=rows, out=rec)
                except mjbatch.SimulationError as exc:
                    failed[np.asarray(exc.ids, dtype=int)] = True
                q = rec["qpos"][:, nsub - 1::nsub]
                v = rec["qvel"][:, nsub - 1::nsub]
                for j, (i, s) in enumerate(zip(rows.tolist(), starts.tolist(), strict=True)):
                    out[i, s + 1:s + count + 1] = q[j][:, angles]
                    speeds[i, s + 1:s + count + 1] = v[j][:, spin]
                done[rows] += count
        return failed

    def _controls(self, idx: ModelIndex, vmax: np.ndarray, nsub: int, nu: int) -> np.ndarray:
        """The whole log's controls, ``(N - 1) * nsub`` physics steps by ``nu``: each command
        held over its sample's physics steps, in the gear servos (with backlash) or,
        clamped to ``vmax``, in the motors; 0 elsewhere (the glue writes the rest). Kept
        for the simulator's next call of the same step and limits."""
        key = (nsub, None if idx.servo is not None else tuple(vmax.tolist()))
        kept = self._control
        if kept is not None and kept[0] == key:
            return kept[1]
        cmd = np.repeat(self.log.u[:self.log.n - 1], nsub, axis=0)
        control = np.zeros((len(cmd), nu))
        if idx.servo is not None:
            control[:, _index(idx.servo)] = cmd
        else:                                   # no gear: the command itself, clamped
            control[:, _index(idx.motor)] = np.minimum(np.maximum(cmd, -vmax), vmax)
        self._control = (key, control)
        return control

    def _run_physical_one(self, params: HeliParams, p: HeliParams) -> np.ndarray:
        """:meth:`_run_physical` of one set (a fit's residual evaluations), stepped on its
        own ``MjData`` as :meth:`Twin.step <twin.plant.twin.Twin.step>` steps: a batch of
        one gives these floats (``mujoco.batch`` is bit-identical to a loop over one
        ``MjData`` per set; its set 0 runs on that very compiled model), but each of its
        calls loads and saves the state row and checks its arguments (a 2 500-sample log,
        load 11: 7.0 us a physics step in a batch of one, 4.9 us here). ``p``: ``params``
        at the log's rate."""
        model = self._models([params])[0]
        idx = self._layout[0]
        d = mujoco.MjData(model)
        w0 = self._write_initial_state(d.qpos, d.qvel)
        mujoco.mj_forward(model, d)
        glue = StepGlue(idx, p.voltage_limits, compiled=self.compiled_glue).rig(d)
        angles, spin, motor = _index(idx.qpos), _index(idx.spin), _index(idx.motor)
        servo = None if idx.servo is None else _index(idx.servo)
        vmax = p.voltage_limits
        n = self.log.n
        out, speeds = np.empty((1, n, 2)), np.empty((1, n, 2))
        out[0, 0], speeds[0, 0] = self.log.initial_state[:2], w0
        qpos, qvel, ctrl, u = d.qpos, d.qvel, d.ctrl, self.log.u
        step, substeps = mujoco.mj_step, range(p.physics_substeps)
        try:
            for k in range(n - 1):
                if servo is not None:
                    ctrl[servo] = u[k]
                else:                           # no gear: the command itself, clamped
                    ctrl[motor] = np.minimum(np.maximum(u[k], -vmax), vmax)
                for _ in substeps:
                    glue()
                    step(model, d)
                out[0, k + 1] = qpos[angles]
                speeds[0, k + 1] = qvel[spin]
            ok = np.isfinite(out).all() and np.isfinite(speeds).all()
        except mujoco.FatalError:                   # MuJoCo raised: as a batch's failed set
            ok = False
        if not ok:
            out[:] = FAILED_ANGLE
            speeds[:] = FAILED_ANGLE
        self.speeds = speeds
        return out

    def _physical_reset(self, b: mjbatch.Batch) -> np.ndarray:
        """Put every set of ``b`` in the log's initial state (the twin's reset: gear at rest,
        rotors at the log's first speeds, 0 where unknown); return those speeds."""
        qpos, qvel = b.bind("qpos"), b.bind("qvel")
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        w0 = self._write_initial_state(qpos, qvel)
        b.forward()
        return w0

    def _write_initial_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Write the log's initial state into ``qpos``, ``qvel`` (one set's 1-D arrays or a
        batch's 2-D ones, sets along the first axis): the angles and rates, the rotors at
        the log's first speeds (0 where unknown), the gear at rest; return those speeds."""
        idx = self._layout[0]
        x0 = self.log.initial_state
        qpos[..., list(idx.qpos)] = x0[:2]
        qvel[..., list(idx.dof)] = x0[2:]
        w0 = np.nan_to_num(self.log.w[0], nan=0.0)
        qvel[..., list(idx.spin)] = w0
        if idx.drive is not None:
            qpos[..., list(idx.drive)] = 0.0
            qpos[..., list(idx.slack)] = 0.0
        return w0

    def _physical_batch(self, params: Sequence[HeliParams], ps: Sequence[HeliParams],
                        threads: int | None = None) -> mjbatch.Batch:
        """A ``mujoco.batch`` whose set ``i`` runs on the model ``params[i]`` compiles to,
        compiling only set 0's: every other set starts from a compiled model of its
        :func:`_template_key` (set 0's, or one kept from an earlier call), its
        :data:`WRITTEN` values are written into the model fields
        (:func:`write_physical_fields`) and ``mj_setConst`` derives the rest. Every array
        field and option then equals the compiled model's bit for bit; the batch's one
        ``stat`` (``meaninertia``, the solver's stopping scale) is set 0's, as with a batch of
        compiled models. Sets whose templates differ in a field the batch cannot hold per
        set are compiled one by one instead (``set_models``). ``ps``: the sets at the log's
        rate (:meth:`params_for`); ``threads``: the batch's (None: :func:`_physical_threads`
        of :attr:`physical_threads`, the stepped path's)."""
        first = self._models(params[:1])[0]
        if self._addresses is None:
            self._addresses = _PhysicalAddresses.of(first)
        key = _template_key(ps[0])
        self._keep(key, first)
        templates = [first] + [first if _template_key(p) == key else self._template(p)
                               for p in ps[1:]]
        k_sets = len(ps)
        if threads is None:
            threads = _physical_threads(k_sets, self.physical_threads)
        b = mjbatch.Batch(first, k_sets, threads)
        if any(t is not first for t in templates):
            _per_rig_models(b, templates)
        if b.models is None:
            write_physical_fields(b, ps, self._addresses)
            b.set_const()
        else:                                   # set_models: one compiled model per set
            b.set_models(None)
            _per_rig_models(b, self._models(params))
        return b

    def _template(self, params: HeliParams) -> mujoco.MjModel:
        """A compiled model of ``params``'s :func:`_template_key` (kept, or compiled)."""
        key = _template_key(params)
        model = self._templates.get(key)
        if model is None:
            model = self._models([params])[0]
        self._keep(key, model)
        return model

    def _keep(self, key: tuple, model: mujoco.MjModel) -> None:
        """Keep ``model`` as the template of ``key``, and the last :data:`TEMPLATES_KEPT`."""
        self._templates.pop(key, None)
        self._templates[key] = model            # most recently used last
        while len(self._templates) > TEMPLATES_KEPT:
            self._templates.pop(next(iter(self._templates)))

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


def _index(addresses: Sequence[int]) -> slice | list[int]:
    """``addresses`` as a basic slice if they are evenly spaced (``(1, 0)``: ``1::-1``), else
    as a list: indexing a column with a slice makes a view instead of building an index
    array on every call (once per sample and physics step of a physical log)."""
    a = [int(i) for i in addresses]
    step = a[1] - a[0] if len(a) > 1 else 1
    if step == 0 or any(b - c != step for c, b in zip(a[:-1], a[1:], strict=True)):
        return a
    stop = a[-1] + step
    return slice(a[0], None if stop < 0 else stop, step)


def _rollout_plan(done: np.ndarray, failed: np.ndarray, n: int, threads: int
                  ) -> tuple[np.ndarray, int]:
    """The sets of a physical log's next ``Batch.rollout`` call and its samples
    (:meth:`LogSimulator._roll`): ``done`` the samples each set has run of ``n``,
    ``failed`` the sets that stopped. Of the sets left, on ``threads`` threads, a multiple
    of ``threads`` (those furthest behind, the lower index first among equals) where
    there are more sets than that, else all; they run for :data:`ROLLOUT_SAMPLES`
    samples or up to the end of the first of them to finish. No sets left: none, 0."""
    live = np.flatnonzero(~failed & (done < n))
    keep = len(live) - len(live) % max(1, threads) if len(live) > threads else len(live)
    if keep < len(live):
        live = np.sort(live[np.argsort(done[live], kind="stable")[:keep]])
    count = min(ROLLOUT_SAMPLES, int((n - done[live]).min())) if len(live) else 0
    return live.astype(np.int32), count


def _frame_class(x: float) -> float | str:
    """0 and values clear of :data:`_FRAME_BAND` by class, others by value."""
    return 0.0 if x == 0.0 else ("clear" if abs(x) >= _FRAME_BAND else x)


def _template_key(params: HeliParams) -> tuple:
    """What a physical template must share with ``params``: every field but
    :data:`WRITTEN`, and whether the beam's centre of mass and principal axes are the
    body's frame (the compiler's ``body_sameframe``, which a field write does not redo)."""
    names, values = _kept_fields(type(params))
    return (names, values(params), _frame_class(max(abs(params.L), abs(params.h))),
            _frame_class(params.beam_tilt))


@functools.cache
def _kept_fields(cls: type) -> tuple[tuple[str, ...], Callable[[object], tuple]]:
    """The fields of ``cls`` a template keeps (all but :data:`WRITTEN`) and their getter."""
    names = tuple(f.name for f in dataclasses.fields(cls) if f.name not in WRITTEN)
    return names, operator.attrgetter(*names)


@dataclass(frozen=True)
class _PhysicalAddresses:
    """Where :func:`write_physical_fields` writes: ids in a physical model."""

    dof: list[int]           #: pitch, yaw hinge dofs
    beam: int                #: the beam body
    rotors: list[int]        #: main, tail rotor bodies
    motor: list[int]         #: pitch_motor, yaw_motor
    thrust: list[int]        #: main, tail thrust actuators
    drag: list[int]          #: main, tail drag actuators
    reverse: list[int]       #: main, tail reverse-thrust corrections
    air: list[int]           #: pitch_air, yaw_air
    servo: list[int] | None  #: pitch, yaw gear servos (None: no backlash)
    slack: list[int] | None  #: pitch, yaw gear slack joints (None: no backlash)

    @classmethod
    def of(cls, model: mujoco.MjModel) -> _PhysicalAddresses:
        idx = ModelIndex.of(model)
        gear = idx.servo is not None
        return cls(dof=list(idx.dof), beam=model.body("pitch_body").id,
                   rotors=[model.body(r).id for r in ROTORS], motor=list(idx.motor),
                   thrust=[idx.aero[0], idx.aero[2]], drag=[idx.aero[1], idx.aero[3]],
                   reverse=list(idx.reverse), air=list(idx.air),
                   servo=list(idx.servo) if gear else None,
                   slack=[model.joint(f"{ch}_gear_slack").id for ch in ("pitch", "yaw")]
                   if gear else None)


def write_physical_fields(target: mjbatch.Batch | mujoco.MjModel,
                          params: Sequence[HeliParams], a: _PhysicalAddresses) -> None:
    """Write set ``i``'s :data:`WRITTEN` values into the per-set model fields of a batch
    ``target`` (or ``params[0]``'s into a model ``target``), as
    :func:`~twin.plant.model_builder.build_spec` compiles them (armature, damping and dry
    friction of the hinges, the beam's mass, centre of mass, inertia and principal axes, the
    rotors' hubs and inertias, the motors' gain and back-EMF bias, the thrust, drag, reverse
    and beam-air gains; with backlash, the gear servos' input range and the slack joints'
    range of ``B1``, ``B2``). The constants MuJoCo derives from them need ``set_const()``
    (``mj_setConst`` on a model).
    ``tests/test_calibration_physical.py`` holds the result equal to the compiled model in
    every field for each of these values."""
    batch = isinstance(target, mjbatch.Batch)
    f = {n: target.expand(n) if batch else getattr(target, n)[None]
         for n in ("dof_armature", "dof_damping", "dof_frictionloss", "body_mass", "body_ipos",
                   "body_inertia", "body_iquat", "body_pos", "actuator_gainprm",
                   "actuator_biasprm") + (("actuator_ctrlrange", "jnt_range")
                                          if a.servo is not None else ())}
    for i, p in enumerate(params):
        if a.servo is not None:
            _write_gear_ranges(f["actuator_ctrlrange"][i], f["jnt_range"][i], p, a)
        f["dof_armature"][i, a.dof] = (p.Jp, p.Jy)
        f["dof_damping"][i, a.dof] = (p.Dp, p.Dy)
        f["dof_frictionloss"][i, a.dof] = (p.coulomb_pitch, p.coulomb_yaw)
        f["body_mass"][i, a.beam] = p.m
        f["body_ipos"][i, a.beam] = (p.L, 0.0, -p.h)
        f["body_inertia"][i, a.beam] = (p.beam_ixx, p.beam_iyy, p.beam_izz)
        half = 0.5 * p.beam_tilt
        f["body_iquat"][i, a.beam] = (np.cos(half), 0.0, -np.sin(half), 0.0)
        f["body_pos"][i, a.rotors] = ((p.rotor_arm_pitch, 0.0, 0.0),
                                      (-p.rotor_arm_yaw, 0.0, 0.0))
        for ch, rotor, j in (("pitch", a.rotors[0], 0), ("yaw", a.rotors[1], 1)):
            inertia = getattr(p, f"rotor_inertia_{ch}")
            f["body_inertia"][i, rotor] = (0.5 * inertia, 0.5 * inertia, inertia)
            gain = getattr(p, f"motor_gain_{ch}")
            f["actuator_gainprm"][i, a.motor[j], 0] = gain
            f["actuator_biasprm"][i, a.motor[j], 2] = -gain * getattr(p, f"motor_emf_{ch}")
            k_t = getattr(p, f"thrust_{ch}")
            f["actuator_gainprm"][i, a.thrust[j], 0] = k_t
            f["actuator_gainprm"][i, a.drag[j], 0] = getattr(p, f"drag_{ch}")
            f["actuator_gainprm"][i, a.reverse[j], 0] = (
                k_t * (getattr(p, f"thrust_reverse_{ch}") - 1.0))
            f["actuator_gainprm"][i, a.air[j], 0] = -getattr(p, f"beam_drag_{ch}")


def _write_gear_ranges(ctrlrange: np.ndarray, jnt_range: np.ndarray, p: HeliParams,
                       a: _PhysicalAddresses) -> None:
    """The ranges of ``B1``, ``B2`` in one set's ``actuator_ctrlrange`` and ``jnt_range``
    rows, as :func:`~twin.plant.model_builder.build_model` writes them (the same float
    operations): each gear servo's input range where its voltage is limited (an unlimited
    channel's rail does not depend on them), each slack joint's range."""
    for servo, vmax in zip(a.servo, p.voltage_limits, strict=True):
        if np.isfinite(vmax):
            ctrlrange[servo] = (-vmax / p.kappa + p.B2, vmax / p.kappa + p.B1)
    jnt_range[a.slack] = (-p.kappa * p.B1, -p.kappa * p.B2)


def rollout_threads_default() -> int:
    """Threads of a physical log's ``Batch.rollout`` calls: the integer in the environment
    variable :data:`THREADS_ENV` where it is set, else the CPUs this process may run on
    (``os.sched_getaffinity``, where the platform has it; else ``os.cpu_count()``)."""
    given = os.environ.get(THREADS_ENV, "").strip()
    if given:
        try:
            return max(1, int(given))
        except ValueError:
            raise ValueError(f"{THREADS_ENV}={given!r}: a thread count (an integer) "
                             "is needed") from None
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _physical_threads(k_sets: int, nthread: int) -> int:
    """Threads for a physical batch of ``k_sets`` sets given ``nthread``: those only for at
    least :data:`PHYSICAL_THREAD_SETS` sets, else one. (Before, a second thread whenever the
    1-minute load average left a core idle: on the idle machine the 2-DOF fit's process CPU
    ran about a seventh over its wall time, the second thread spinning.)"""
    return max(1, nthread) if k_sets >= PHYSICAL_THREAD_SETS else 1
