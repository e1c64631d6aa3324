"""The compiled single-rig closed loop: ANNIBOCC on ``sim:``, chunks of steps in one call.

:func:`~twin.run.loop.run_closed_loop` runs its steps here where this path is exactly
equivalent to its Python loop (:func:`compiled_loop` says where): the law is
:class:`~controllers.annibocc.ANNIBOCC` on its numba backend, the rig a
:class:`~twin.hal.sim.SimRig` of the ideal structure (backlash on or off, encoders quantised
or exact), bare or under its :class:`~twin.hal.safety.SafeRig` layer. Every other law, rig
or structure runs the Python loop, and so does a rig, layer, twin or law with a method
replaced on the object itself (a test's spy), a twin module whose ``mj_step`` is wrapped, or
a MuJoCo global callback (``mjcb_*``) installed; each is checked again before every chunk
(one installed by a sink or ``progress`` during the run: the Python loop's steps from
there; a callback's error from a chunk would end the process in MuJoCo's error handler).
Another thread's doing so during a chunk is not seen.

A chunk of up to :data:`CHUNK_STEPS` control steps is one call of
:func:`twin.run._compiled_kernel.run_chunk`: per step the sample, the layer's envelope test,
the law's compiled step, the layer's clamp, the twin's periods (``mj_step`` through its C
symbol, with the backlash follower clamped into the motors before each), the twin's failure
test and the run log's row, with no Python between two physics steps (the Python between
them evicted MuJoCo's code and data from the caches: ``docs/benchmarks.md``). Between two
chunks one step runs through the Python loop's body, with the rig's own ``read`` and
``write``: the first step of the run and of each run-log block (they lay the block out),
the step after each chunk (the layer's watchdog and flags see its real sample), and any step
a chunk hands back. Ctrl-C, the recorder's ``update`` and ``progress`` come between chunks;
a chunk ends at each step ``progress`` is called for, so that ``progress`` is called at the
Python loop's steps, with the run as far as there (a callback that changes the layer's
settings, disarms or raises there does so at the same step on both paths); a sink's
``update`` is called once per chunk, with its last step (one that acts on the run acts at
a chunk's end).

What makes it the same run, bit for bit (``tests/test_compiled_loop.py`` holds it so):

- the reference is tabulated in Python per chunk, at the ``t`` the Python loop would pass
  (the twin's accumulated time less the first sample's, the same float additions), so any
  reference and the take-off plan work unchanged; the kernel checks each step's ``t``
  against its row; a reference that raises, or whose sample the run log would refuse (not
  arrays of shape (2,)), ends the tabulation there, and the Python step at that ``t`` calls
  it again (a reference is a function of ``t``);
- the safety layer's checks are its own figures, read from the :class:`SafeRig` object (its
  ``envelope.bounds`` and ``voltage_limits``) before each chunk (a new envelope or limits
  assigned during a run, by a sink, say, holds from the next chunk); the kernel runs only the common
  case, and hands the step back to Python where the envelope's fast test fails or the law
  returns an error code (nothing of that step is committed): the Python step then makes the
  layer's and the law's own decision and raises their own errors, at the same step;
- the layer's watchdog timeout is read before each chunk, and the chunk leaves the layer's
  watchdog state as the Python steps' ``write`` would (the rig time of its last command), so
  the watchdog, judged on the real samples of the Python steps, trips where and only where
  the Python loop would (on a lockstep twin: only under a timeout shorter than a period,
  which a chunk never runs under); a timeout of two periods or less, or a latched
  watchdog, runs the Python loop's steps;
- MuJoCo's warnings or a non-finite velocity after a step's periods: the twin's state is
  committed and the twin raises its own :class:`~twin.errors.SimulationUnstable`
  (:meth:`~twin.plant.twin.Twin.check_failure`), at the same step.

Timing columns: a compiled step's ``compute_s`` is NaN (the law is not timed apart from the
physics) and its ``period_s`` the chunk's wall time over its steps; the Python steps time
themselves as the Python loop does. A MuJoCo *error* (``mju_error``: an arena overflow, not
a warning) inside a chunk cannot reach Python as ``mujoco.FatalError``.
"""

from __future__ import annotations

import ctypes
import functools
import math
import struct
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from controllers.annibocc import ANNIBOCC
from controllers.annibocc_law import DIAGNOSTICS
from controllers.base import FloatReference, reference_floats
from twin.hal.safety import SafeRig
from twin.hal.sim import SimRig
from twin.run import _compiled_kernel as kern

if TYPE_CHECKING:
    from twin.run.loop import _Run

__all__ = ["CHUNK_STEPS", "CompiledLoop", "compiled_loop"]

#: The most control steps of one compiled call (none under a watchdog of two periods or less).
CHUNK_STEPS = 250
_SIM_FLAGS = ("armed",)
_SAFE_FLAGS = ("armed", "saturated", "watchdog")
_pack_ref = struct.Struct("7d").pack_into
_BIG = 1.7976931348623157e308   # sys.float_info.max: SafeRig's clip of its bounds


@functools.cache
def mj_step_address() -> int:
    """The address of ``mj_step`` in the libmujoco the ``mujoco`` package loaded (the same
    file, opened again: the same library, the same globals)."""
    path = None
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                if "libmujoco.so" in line:
                    path = line.split(None, 5)[5].strip()
                    break
    except OSError:
        pass
    if path is None:
        raise OSError("the libmujoco the mujoco package loaded was not found")
    lib = ctypes.CDLL(path)
    step = lib.mj_step
    step.argtypes, step.restype = [ctypes.c_void_p, ctypes.c_void_p], None
    return int(ctypes.cast(step, ctypes.c_void_p).value)


def _pairs(ref: Any) -> bool:
    """``ref``'s three signals are arrays of shape (2,), as the run log's row takes them
    (anything else: the Python step's ``put_step`` judges it)."""
    return all(type(a) is np.ndarray and a.shape == (2,)
               for a in (ref.y_d, ref.yd_dot, ref.yd_ddot))


def compiled_loop(controller: Any, rig: Any) -> CompiledLoop | None:
    """The compiled path for ``controller`` on ``rig``, or None where it would not be the
    Python loop's run bit for bit (module docstring)."""
    if not kern.AVAILABLE:
        return None
    if type(controller) is not ANNIBOCC or controller.backend != "numba":
        return None
    safe, sim = (rig, rig.rig) if type(rig) is SafeRig else (None, rig)
    if type(sim) is not SimRig or sim.twin.compiled_plan() is None:
        return None
    if _patched(safe, sim, sim.twin, controller):
        return None
    period = float(rig.period)
    chunk = CHUNK_STEPS if safe is None else _watchdog_chunk(safe.watchdog_s, period)
    if chunk < 1:
        return None
    try:
        address = mj_step_address()
    except OSError:
        return None
    return CompiledLoop(controller, safe, sim, chunk, address)


def _watchdog_chunk(watchdog_s: float | None, period: float) -> int:
    """The most steps of a chunk under the layer's watchdog timeout ``watchdog_s`` (s; None:
    :data:`CHUNK_STEPS`): :data:`CHUNK_STEPS` for a timeout over two periods, 0 for one of
    two periods or less, or NaN (the Python loop's steps judge it).

    A chunk need not be shorter than the timeout: on the lockstep twin each step's sample
    comes one period (the same float additions) after the previous step's command, so the
    layer, judging every step, would trip only on a timeout shorter than a period; and
    :meth:`CompiledLoop._commit` leaves its watchdog state as the chunk's last ``write``
    would, so the next Python step judges it from there (before 2026-12-21 19:45 UTC the
    chunk was cut to the timeout less two periods, 98 steps under the default 0.1 s: a
    Python step every 99, most of the layer's cost on this path)."""
    if watchdog_s is None:
        return CHUNK_STEPS
    wd = float(watchdog_s)
    if not wd > 2.0 * period:   # NaN too
        return 0
    return CHUNK_STEPS


#: Methods whose replacement on an object (a test's spy, a probe) leaves it not the plain
#: class the compiled path stands for.
_METHODS = ("open", "arm", "read", "write", "disarm", "close", "step", "sample", "compute",
            "reset")


#: MuJoCo's global callbacks: one installed (a Python function, say, whose exception the
#: binding raises after ``mujoco.mj_step``) leaves ``mj_step`` from compiled code not the same.
_CALLBACKS = ("act_bias", "act_dyn", "act_gain", "contactfilter", "control", "passive",
              "sensor", "time")


def _patched(*objects: object) -> bool:
    """One of ``objects`` (a rig, the layer, the twin) has a method replaced on itself, the
    twin's module its ``mj_step`` (``tools/loop_cache.py`` times it so), or MuJoCo has a
    global callback installed."""
    from twin.plant import twin as twin_module

    if twin_module.mj_step is not mujoco.mj_step:
        return True
    if any(getattr(mujoco, f"get_mjcb_{name}")() is not None for name in _CALLBACKS):
        return True
    for obj in objects:
        if obj is not None and any(name in vars(obj) for name in _METHODS):
            return True
    return False


class CompiledLoop:
    """The steps of one run on the compiled path (:func:`compiled_loop` builds it)."""

    def __init__(self, controller: ANNIBOCC, safe: SafeRig | None, sim: SimRig, chunk: int,
                 address: int) -> None:
        self.controller, self.safe, self.sim, self.chunk = controller, safe, sim, chunk
        self.address = address
        self.flag_keys = _SIM_FLAGS if safe is None else _SAFE_FLAGS
        self.ref_rows = np.zeros((chunk, 7))
        self.ref_times = np.zeros(chunk)   # each step's sample time (the twin's), s
        self.state = np.zeros(kern.STATE_SIZE)
        #: steps the compiled chunks ran (the rest ran in Python)
        self.compiled_steps = 0
        self._no_layer = (np.zeros(8), np.zeros(4))
        self._layer_of: tuple[int, int] | None = None
        self._layer_arrays = self._no_layer
        self._layer_keep: tuple[object, object] | None = None

    def steps(self, run: _Run, progress: Callable[[int, int], None] | None) -> None:
        """:meth:`twin.run.loop._Run.steps` on this path (``run.k``: steps done)."""
        first, n_steps = run.first, run.n_steps
        clock = time.perf_counter
        update = None if run.sink is None else run.sink.update
        every = max(1, n_steps // 100)
        t_start, expect, k = first.t, first.seq, 0
        last = clock()
        try:
            while k < n_steps:
                if k:
                    k0 = k
                    # the chunk ends at the next step progress is called for (the Python
                    # loop's steps: a callback that acts there acts at the same step)
                    end = n_steps if progress is None else min(n_steps, -(-k // every) * every + 1)
                    k, unstable = self._chunk(run, k, end, t_start)
                    if k > k0:
                        expect += k - k0
                        last = clock()
                        if update is not None:
                            update(k - 1)
                        if progress is not None and (k - 1) // every * every >= k0:
                            progress((k - 1) // every * every, n_steps)
                    if unstable:
                        self.sim.twin.check_failure()   # raises SimulationUnstable
                        raise RuntimeError("compiled loop: the twin's failure test fired, "
                                           "but the twin found no failure")
                    if k >= n_steps:
                        break
                # one step of the Python loop (_Run.python_steps)
                expect, last, sample = run.python_steps(k, k + 1, progress, expect, last)
                if tuple(sample.flags) != self.flag_keys:
                    self.chunk = 0   # another layout of flags: the Python loop from here
                k += 1
        finally:
            run.k = k

    def _chunk(self, run: _Run, k: int, n_steps: int, t_start: float) -> tuple[int, bool]:
        """Run steps from ``k`` compiled as far as they may go: ``(next k, unstable)``."""
        runlog, safe, sim = run.runlog, self.safe, self.sim
        if ((safe is not None and safe.rig is not sim)
                or _patched(safe, sim, sim.twin, self.controller)):
            # what compiled_loop refused, done since (by a sink or progress: a MuJoCo
            # callback installed, a method or the twin's mj_step replaced, another backend
            # under the layer): the Python loop's steps from here
            self.chunk = 0
            return k, False
        first_row, block = runlog._at
        i0 = k - first_row
        limit = self.chunk   # the layer's watchdog now (a sink may have set another)
        if safe is not None:
            limit = min(limit, _watchdog_chunk(safe.watchdog_s, float(safe.period)))
        room = min(limit, n_steps - k, block.capacity - i0)
        if (room <= 0 or block._flag_keys != self.flag_keys or block._packed is None
                or block._packed_layout is not DIAGNOSTICS or not sim.armed
                or (safe is not None and (not safe.armed or safe.watchdog_latched))):
            return k, False
        plan = sim.twin.compiled_plan()
        if plan is None:
            return k, False
        ints, floats, warn, seen = plan
        state = self.state
        twin_state, steps = sim.twin.compiled_state()
        state[:9] = twin_state
        state[kern.S_SAT] = 1.0 if safe is not None and safe.saturated else 0.0
        state[kern.S_SENT_P:kern.S_SENT_Y + 1] = sim.last_sent
        count = self._tabulate(run.reference, float(twin_state[0]), t_start, room,
                               float(floats[kern.F_DT]), int(ints[kern.I_SUBSTEPS]))
        if count == 0:
            return k, False
        env, lim = self._layer()
        m, d = sim.twin.model, sim.twin.data
        w, feat_t, s, u_prev = self._law()
        base, steps0, code, done = self.compiled_steps, int(steps[0]), -1, 0
        c0 = time.perf_counter()
        try:
            code, done = kern.run_chunk(
                self.address, m._address, d._address, d.qpos, d.qvel, d.ctrl, warn, seen,
                ints, floats, state, steps, self.ref_rows, self.controller._kernel_args[0], w,
                feat_t, s, u_prev, block.rows, block.seq, block._flag_bits, block._packed, i0,
                count, t_start, safe is not None, env, lim)
            self._settle(runlog, block, steps, k, i0, code, done, time.perf_counter() - c0,
                         base)
        except BaseException:   # KeyboardInterrupt, SystemExit from a signal handler, ...
            # A stop signal that came during the chunk is raised as its call returns (the
            # interpreter's first check), its result lost; the steps it committed are in
            # ``steps`` and ``state``: they are settled (again: it is idempotent) first, so
            # that the twin, the rig, the layer and the log agree when the run stops.
            if code < 0:
                done = int(steps[0]) - steps0
                if done and kern._failed(warn, seen, d.qvel):
                    code, done = kern.UNSTABLE, done - 1
            self._settle(runlog, block, steps, k, i0, code, done, time.perf_counter() - c0,
                         base)
            raise
        return k + done, code == kern.UNSTABLE

    def _settle(self, runlog: Any, block: Any, steps: np.ndarray, k: int, i0: int, code: int,
                done: int, wall: float, base: int) -> None:
        """A chunk's ``done`` steps from ``k`` (row ``i0`` of ``block``) into the twin, the
        rig, the layer and the run log; done again, the same (``base``: the compiled steps
        before the chunk)."""
        self._commit(self.state, steps, done)
        if code == kern.UNSTABLE:
            block._packed[i0 + done] = math.nan   # the law's row of the step not logged
        if done:
            block.rows[i0:i0 + done, 22] = wall / done
            block.n = i0 + done
            runlog.n = k + done
            self.compiled_steps = base + done

    def warm(self) -> None:
        """Compile the chunk (or load it from numba's cache) before the rig is armed, with
        arrays of the types the run passes, on a call that runs no step."""
        ints, floats, warn, seen = self.sim.twin.compiled_plan()
        m, d = self.sim.twin.model, self.sim.twin.data
        w, feat_t, s, u_prev = self._law()
        env, lim = self._layer()
        kern.run_chunk(self.address, m._address, d._address, d.qpos, d.qvel, d.ctrl, warn,
                       seen, ints, floats, np.zeros(kern.STATE_SIZE),
                       np.zeros(1, dtype=np.int64), self.ref_rows,
                       self.controller._kernel_args[0], w, feat_t, s, u_prev,
                       np.zeros((2, 25)), np.zeros(1, dtype=np.int64),
                       np.zeros((1, 8), dtype=bool), np.zeros((1, DIAGNOSTICS.size)), 0, 0,
                       0.0, self.safe is not None, env, lim)

    def _tabulate(self, reference: Callable[[float], Any], now: float, t_start: float,
                  count: int, dt: float, substeps: int) -> int:
        """The reference rows of the next ``count`` steps (``t`` as the Python loop computes
        it: the twin's time, ``substeps`` additions of ``dt`` a step); fewer where the
        reference raises (the Python step then calls it again)."""
        rows, pack, times = self.ref_rows, _pack_ref, self.ref_times
        for j in range(count):
            t = now - t_start
            try:
                r = reference(t)
                if type(r) is FloatReference:
                    values = r.floats
                elif _pairs(r):
                    values = reference_floats(r)
                else:   # not what the run log stores: the Python step refuses it
                    return j
                pack(rows, 56 * j, t, *values)
                times[j] = now
            except Exception:   # noqa: BLE001 - the Python step raises it, in its place
                return j
            for _ in range(substeps):
                now += dt
        return count

    def _layer(self) -> tuple[np.ndarray, np.ndarray]:
        """The safety layer's envelope bounds and clamp, from its public properties (as
        ``SafeRig`` derives its own: bounds clipped to the finite floats); built again
        whenever the layer holds another envelope or limits object (each is replaced whole,
        never changed in place)."""
        safe = self.safe
        if safe is None:
            return self._no_layer
        envelope, limits = safe.envelope, safe.voltage_limits
        if self._layer_of != (id(envelope), id(limits)):
            flat = np.asarray(limits, dtype=float).reshape(-1)
            vp, vy = min(float(flat[0]), _BIG), min(float(flat[-1]), _BIG)
            self._layer_arrays = (np.array(envelope.bounds, dtype=float),
                                  np.array((-vp, vp, -vy, vy)))
            self._layer_of = (id(envelope), id(limits))
            self._layer_keep = (envelope, limits)   # the ids stay theirs while held
        return self._layer_arrays

    def _law(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The law's arrays its compiled step works on in place (W, features, S, u_prev)."""
        _, w, feat_t, s, u_prev = self.controller._kernel_args
        return w, feat_t, s, u_prev

    def _commit(self, state: np.ndarray, steps: np.ndarray, done: int) -> None:
        """The chunk's end state into the twin, the rig and the layer (what their Python
        steps keep, the layer's watchdog too: the rig time of the last step's read is that
        of its last command, as :meth:`SafeRig.write` keeps it, so that a timeout a sink
        sets between two chunks is judged from there, as in the Python loop)."""
        self.sim.twin.commit_compiled(state, steps)
        sent = state[kern.S_SENT_P:kern.S_SENT_Y + 1].copy()
        self.sim.last_sent = sent
        safe = self.safe
        if safe is not None:
            safe.saturated = bool(state[kern.S_SAT])
            safe.last_sent = sent
            if done:
                t = safe._t_last_read = safe._t_last_write = float(self.ref_times[done - 1])
                safe._deadline = t + safe._wd

