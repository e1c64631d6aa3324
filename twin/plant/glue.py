"""The physical structure's glue before every physics step: one rig's and a batch's.

MuJoCo's actuators are affine in ctrl, length and velocity; the physical structure
(:func:`~twin.plant.model_builder.build_model`, ``structure = "physical"``) needs forces in
``w|w|``, and backlash needs the gear follower's position as the motors' input. So before
every physics step the caller writes into ``ctrl``, from the state at the start of the step:

* the gear follower ``drive + slack`` of each channel, clamped to the voltage limits
  (``max`` then ``min``, a NaN kept), into its motor (with backlash);
* each rotor's thrust and drag ``w|w|`` of its spin speed ``w``, the reverse-thrust
  correction ``min(w|w|, 0)`` (written ``(a - |a|) * 0.5``: exact for ``|a| < 8.9e307``,
  and MuJoCo rejects ``|qvel| > 1e10`` long before), and the beam's air drag ``q'|q'|`` of
  the pitch and yaw hinges (physical structure).

:func:`rows_glue` is that glue, written once, for rigs along the first axis (one rig is a
batch of one). :class:`StepGlue` runs it for a batch or one ``MjData``: compiled by numba
from that function where numba is installed (the ``fast`` extra), else interpreted on one
rig's memoryviews (their items are Python floats) or, for a batch, as the same operations
on whole columns in 8 numpy calls. Every path gives the same floats: the same
IEEE operations in the same order, no fast-math (``tests/test_glue.py``,
``tests/test_calibration_physical.py`` and the batch-against-twin tests hold them bit for bit).

MuJoCo's own mechanisms were weighed first (MuJoCo 4.2): its DC-motor gain and bias
(``mjGAIN_DCMOTOR``, ``mjBIAS_DCMOTOR``: back-EMF, cogging, LuGre friction) have no
``w|w|`` term. A user callback (``mjcb_act_bias`` or ``mjcb_control``) installed as a
Python function costs about 1.8 us a physics step on this machine (the interpreted glue:
about 0.7 us) and ``mujoco.batch`` refuses it; one installed as a C function (a numba
``cfunc``) costs nothing measurable per call, but must read ``mjData`` through raw struct
pointers whose field offsets the bindings do not expose. :class:`StepCallback` is that C
function, for calibrate's log simulator only (it finds the offsets by searching the
struct for the arrays' addresses, and is installed only while a log rolls out, so that a
``mujoco.batch`` runs a whole log without a Python step: ``docs/calibration.md`` section
10); ``Twin`` and ``BatchTwin`` keep the glue before the step.

The callback is process-global: MuJoCo has one ``mjcb_control``, and while
:class:`StepCallback` is entered every ``mj_step`` and ``mj_forward`` of *any* model in
*any* thread of the process runs it (a ``RigServer`` thread of a test, a user's own model,
every thread of a ``mujoco.batch``). Guarded: the callback returns at once unless the
stepped model's first struct words (``nq, nv, nu`` in MuJoCo 4.2, checked when the
callback is built: :class:`StructLayoutError` where they are not) are the sizes it was
built for, so a model of other sizes is stepped untouched rather than written out of
range; and the struct is read only as far as the three array pointers it needs. Not
guarded: two models of the same ``nq, nv, nu`` are not told apart (a second rig of the
same structure, or another model that happens to have those sizes, gets this glue while
it is armed), and another thread's ``mjcb_control`` installed in between is overwritten.
"""

from __future__ import annotations

import ctypes
import functools

import mujoco
import numpy as np

from twin.plant.model_builder import ModelIndex

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "StepCallback", "StepGlue", "StructLayoutError", "plan_of",
           "rows_glue", "set_air_ctrl"]

#: numba is installed: :class:`StepGlue` runs the compiled :func:`rows_glue` by default.
AVAILABLE = numba is not None

# The plan of :func:`rows_glue`: a flat int sequence of addresses
N_GEAR = 0      #: gear channels (0 without backlash, else 2)
N_AIR = 1       #: rotors with air terms (0 in the ideal structure, else 2)
GEAR = 2        #: first gear channel: qpos of its driver and slack, ctrl of its motor
GEAR_SIZE = 3
AIR = GEAR + 2 * GEAR_SIZE   #: first rotor: qvel of its spin, ctrls of thrust, drag, reverse
AIR_SIZE = 6                 #: thrust, then the qvel of hinge k and the ctrl of its air drag
PLAN_SIZE = AIR + 2 * AIR_SIZE


def rows_glue(qpos, qvel, ctrl, lim, plan) -> None:  # noqa: ANN001 - arrays or memoryviews
    """Write the motor and air ctrls of every rig (row) from its state (the module's glue).

    Parameters
    ----------
    qpos, qvel, ctrl
        ``(K, nq)``, ``(K, nv)``, ``(K, nu)``: K rigs' ``MjData`` arrays (one rig's as a
        row), or 2-D memoryviews of them (items read and written as Python floats).
    lim
        ``(K, 4)``: per rig ``(lo_pitch, hi_pitch, lo_yaw, hi_yaw)``, the motors' clamp, V.
    plan
        The addresses (``N_GEAR`` ... ``PLAN_SIZE``), from :func:`plan_of`.
    """
    for i in range(len(qvel)):
        for c in range(plan[N_GEAR]):
            g = GEAR + GEAR_SIZE * c
            t = qpos[i, plan[g]] + qpos[i, plan[g + 1]]
            lo = lim[i, 2 * c]
            hi = lim[i, 2 * c + 1]
            # max then min as comparisons: np.maximum/np.minimum's floats, NaN kept
            ctrl[i, plan[g + 2]] = lo if t < lo else (hi if t > hi else t)
        for k in range(plan[N_AIR]):
            r = AIR + AIR_SIZE * k
            w = qvel[i, plan[r]]
            a = w * abs(w)
            ctrl[i, plan[r + 1]] = a
            ctrl[i, plan[r + 2]] = a
            ctrl[i, plan[r + 3]] = (a - abs(a)) * 0.5
            v = qvel[i, plan[r + 4]]
            ctrl[i, plan[r + 5]] = v * abs(v)


def plan_of(idx: ModelIndex, *, gear: bool = True) -> tuple[int, ...]:
    """The addresses :func:`rows_glue` reads and writes in a model of ``idx`` (``gear``:
    the follower clamp too, where the model has backlash)."""
    plan = [0] * PLAN_SIZE
    if gear and idx.drive is not None:
        plan[N_GEAR] = 2
        for c in (0, 1):
            g = GEAR + GEAR_SIZE * c
            plan[g:g + GEAR_SIZE] = (idx.drive[c], idx.slack[c], idx.motor[c])
    if idx.spin is not None:
        plan[N_AIR] = 2
        for k in (0, 1):
            r = AIR + AIR_SIZE * k
            plan[r:r + AIR_SIZE] = (idx.spin[k], idx.aero[2 * k], idx.aero[2 * k + 1],
                                    idx.reverse[k], idx.dof[k], idx.air[k])
    return tuple(int(a) for a in plan)


_rows_compiled = numba.njit(cache=True, nogil=True)(rows_glue) if AVAILABLE else None


class StepGlue:
    """:func:`rows_glue` for the rigs of one structure: a batch's, or one ``MjData``'s.

    Parameters
    ----------
    idx
        The model's addresses.
    vmax
        The motors' voltage limits [pitch, yaw], V: ``(2,)`` for every rig, or ``(K, 2)``
        per rig of a batch of K; the clamp is ``[-vmax, vmax]``.
    compiled
        Run numba's compilation of :func:`rows_glue` (default: where numba is installed).
    gear
        Clamp the gear follower into the motors (where the model has backlash); ``False``:
        the air ctrls only (a reset's).
    """

    def __init__(self, idx: ModelIndex, vmax: np.ndarray, *, compiled: bool | None = None,
                 gear: bool = True) -> None:
        self.compiled = AVAILABLE if compiled is None else bool(compiled)
        if self.compiled and not AVAILABLE:
            raise ImportError("the compiled glue needs numba: pip install heli2dof[fast]")
        self.plan = plan_of(idx, gear=gear)
        self._plan = np.array(self.plan, dtype=np.int64)
        hi = np.atleast_2d(np.asarray(vmax, dtype=float))
        self._lo = np.ascontiguousarray(-hi)
        self._hi = np.ascontiguousarray(hi)
        #: (K, 4) the clamp [lo_pitch, hi_pitch, lo_yaw, hi_yaw] of each rig, V
        self.lim = np.ascontiguousarray(np.stack((-hi[:, 0], hi[:, 0], -hi[:, 1], hi[:, 1]),
                                                 axis=1))
        # index arrays, not lists: numpy converts a list at every fancy index
        columns = tuple(np.array(c, dtype=np.intp) for c in _columns(self.plan))
        self._drive, self._slack, self._motor = columns[:3]
        self._air = columns[3:]

    def rig(self, data: mujoco.MjData) -> functools.partial:
        """The glue of one rig's ``data`` as a call without arguments (a step's hot path:
        numba's compiled :func:`rows_glue` on its arrays as one row each, or the function
        itself on memoryviews of them)."""
        rows = (data.qpos[None], data.qvel[None], data.ctrl[None])    # live (1, n) views
        if self.compiled:
            return functools.partial(_rows_compiled, *rows, self.lim, self._plan)
        return functools.partial(rows_glue, *(memoryview(a) for a in rows),
                                 memoryview(self.lim), self.plan)

    def __call__(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Write the ctrls of every rig (row) of the 2-D ``qpos``, ``qvel``, ``ctrl``."""
        if self.compiled:
            lim = self.lim if len(self.lim) == len(qvel) else np.broadcast_to(
                self.lim, (len(qvel), 4))
            _rows_compiled(qpos, qvel, ctrl, lim, self._plan)
            return
        if len(self._drive):
            tau = qpos[:, self._drive] + qpos[:, self._slack]
            np.maximum(tau, self._lo, out=tau)
            np.minimum(tau, self._hi, out=tau)
            ctrl[:, self._motor] = tau
        _air_numpy(qvel, ctrl, *self._air)


def _columns(plan: tuple[int, ...]) -> tuple[list[int], ...]:
    """The column lists of the numpy path for ``plan``: follower drives, slacks and
    motors; the hinge and spin speeds, where each ``w|w|`` goes, and the reverse ctrls."""
    gears = [GEAR + GEAR_SIZE * c for c in range(plan[N_GEAR])]
    rotors = [AIR + AIR_SIZE * k for k in range(plan[N_AIR])]
    return ([plan[g] for g in gears], [plan[g + 1] for g in gears],
            [plan[g + 2] for g in gears],
            [plan[r] for r in rotors] + [plan[r + 4] for r in rotors],
            [plan[r + j] for r in rotors for j in (1, 2)] + [plan[r + 5] for r in rotors],
            [0, 0, 1, 1, 2, 3][:3 * len(rotors)], [plan[r + 3] for r in rotors])


def _air_numpy(qvel: np.ndarray, ctrl: np.ndarray, speeds: np.ndarray, into: np.ndarray,
               source: np.ndarray, reverse: np.ndarray) -> None:
    """The air ctrls of :func:`rows_glue` for every row in 4 whole-batch numpy calls."""
    if len(speeds):
        a = qvel[:, speeds]
        a *= np.abs(a)
        ctrl[:, into] = a[:, source]
        ctrl[:, reverse] = (a[:, :2] - np.abs(a[:, :2])) * 0.5


def set_air_ctrl(idx: ModelIndex, qvel: np.ndarray, ctrl: np.ndarray) -> None:
    """Write the air ctrls alone (no gear clamp) from ``qvel``: one rig's 1-D arrays or a
    batch's 2-D ones (rigs along the first axis); what a reset does before ``mj_forward``."""
    columns = [np.array(c, dtype=np.intp) for c in _columns(plan_of(idx, gear=False))[3:]]
    if np.ndim(qvel) == 1:
        _air_numpy(qvel[None], ctrl[None], *columns)
    else:
        _air_numpy(qvel, ctrl, *columns)


# ---------------------------------------------------------------------- the C callback
#: Words of an ``mjData`` struct read at a time while it is searched for its array pointers
#: (:func:`_data_offsets`): the search stops at the first chunk that holds all three.
_SCAN_CHUNK = 256
#: Bound of that search, words: past it the pointers are not this MuJoCo's layout. MuJoCo
#: 4.2 keeps them at words 20085 to 20093 (behind the solver statistics, about 160 kB),
#: well inside its struct; the bound is past the struct's end, which only a failing
#: search reads toward.
_DATA_WORDS = 1 << 15
#: The callback's integer configuration (:func:`_callback`): armed flag, sizes, the
#: pointers' offsets in ``mjData`` (words), the words of the struct it reads (the largest
#: offset + 1), then the plan; its floats are the clamp.
_ARMED, _NQ, _NV, _NU, _OFF, _SPAN, _PLAN = 0, 1, 2, 3, 4, 7, 8
_CONFIG_SIZE = _PLAN + PLAN_SIZE


class StructLayoutError(RuntimeError):
    """MuJoCo's ``mjModel`` or ``mjData`` struct is not laid out as :class:`StepCallback`
    reads it (another MuJoCo version): the callback refuses rather than write out of
    range."""


def _read_words(address: int, start: int, count: int) -> np.ndarray:
    """A copy of the ``count`` int64 words at ``address + 8 * start`` (a struct's)."""
    return np.frombuffer(ctypes.string_at(address + 8 * start, 8 * count), dtype=np.int64)


#: The offsets :func:`_data_offsets` last found (one layout per MuJoCo build): checked
#: first, three words read, before the struct is searched again.
_known_offsets: tuple[int, int, int] | None = None


def _data_offsets(data: mujoco.MjData) -> tuple[int, int, int]:
    """Word offsets of ``qpos``, ``qvel`` and ``ctrl`` in the ``mjData`` struct behind
    ``data`` (MuJoCo's headers are not exposed to Python: the struct is searched for the
    arrays' addresses, :data:`_SCAN_CHUNK` words at a time, and no further than the chunk
    that holds the last of them; a zero-size array beside one may share its address,
    which reads the same memory). The offsets found last are tried first: where the
    three words there hold ``data``'s addresses, no search. Raises
    :class:`StructLayoutError` where one is not in the first :data:`_DATA_WORDS` words."""
    global _known_offsets
    names = ("qpos", "qvel", "ctrl")
    want = [getattr(data, name).ctypes.data for name in names]
    if _known_offsets is not None and all(
            int(_read_words(data._address, o, 1)[0]) == a
            for o, a in zip(_known_offsets, want, strict=True)):
        return _known_offsets
    _known_offsets = _scan_offsets(data, names, want)
    return _known_offsets


def _scan_offsets(data: mujoco.MjData, names: tuple[str, ...],
                  want: list[int]) -> tuple[int, int, int]:
    """The search of :func:`_data_offsets`: ``names``' offsets, by their addresses."""
    found: list[int | None] = [None, None, None]
    for start in range(0, _DATA_WORDS, _SCAN_CHUNK):
        raw = _read_words(data._address, start, min(_SCAN_CHUNK, _DATA_WORDS - start))
        for j, address in enumerate(want):
            hits = np.flatnonzero(raw == address)
            if found[j] is None and len(hits):
                found[j] = start + int(hits[0])
        if None not in found:
            return found[0], found[1], found[2]
    missing = ", ".join(f"mjData.{n}" for n, f in zip(names, found, strict=True) if f is None)
    raise StructLayoutError(
        f"{missing} not found in the mjData struct's first {_DATA_WORDS} words: MuJoCo "
        f"{mujoco.__version__} does not lay mjData out as the step callback reads it")


def _check_model(model: mujoco.MjModel) -> tuple[int, int, int]:
    """``(nq, nv, nu)`` of ``model``, checked against the first three int64 words of its
    ``mjModel`` struct, which the callback reads to tell models apart (MuJoCo 4.2's
    layout); raises :class:`StructLayoutError` where they differ."""
    sizes = (int(model.nq), int(model.nv), int(model.nu))
    words = tuple(int(w) for w in _read_words(model._address, 0, 3))
    if words != sizes:
        raise StructLayoutError(
            f"the mjModel struct's first words are {words}, not nq, nv, nu = {sizes}: "
            f"MuJoCo {mujoco.__version__} does not lay mjModel out as the step callback "
            "reads it")
    return sizes


@functools.cache
def _callback() -> tuple[object, np.ndarray, np.ndarray]:
    """numba's ``cfunc`` of :func:`rows_glue` as MuJoCo's ``mjcb_control`` (one rig: the
    ``mjData`` it is called with) and the configuration arrays it reads (int64, float64:
    the clamp). Compiled once per process (about a second): the arrays' addresses are
    constants of the compiled code."""
    from numba import carray, types
    from numba.extending import intrinsic

    config, lim = np.zeros(_CONFIG_SIZE, dtype=np.int64), np.zeros((1, 4))
    at_config, at_plan = config.ctypes.data, config.ctypes.data + 8 * _PLAN
    at_lim = lim.ctypes.data

    @intrinsic
    def _pointer(typingctx, value):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            return builder.inttoptr(args[0], context.get_value_type(types.voidptr))
        return types.voidptr(types.int64), codegen

    glue = _rows_compiled

    def control(model, data):  # noqa: ANN001, ANN202 - MuJoCo's callback signature
        cfg = carray(_pointer(at_config), (_PLAN,), np.int64)
        if cfg[_ARMED] == 0:
            return
        sizes = carray(model, (3,), np.int64)       # nq, nv, nu (checked: _check_model)
        if sizes[0] != cfg[_NQ] or sizes[1] != cfg[_NV] or sizes[2] != cfg[_NU]:
            return                                  # another model: left untouched
        words = carray(data, (cfg[_SPAN],), np.int64)
        qpos = carray(_pointer(words[cfg[_OFF]]), (1, cfg[_NQ]), np.float64)
        qvel = carray(_pointer(words[cfg[_OFF + 1]]), (1, cfg[_NV]), np.float64)
        ctrl = carray(_pointer(words[cfg[_OFF + 2]]), (1, cfg[_NU]), np.float64)
        glue(qpos, qvel, ctrl, carray(_pointer(at_lim), (1, 4), np.float64),
             carray(_pointer(at_plan), (PLAN_SIZE,), np.int64))

    compiled = numba.cfunc(types.void(types.voidptr, types.voidptr), nopython=True)(control)
    return compiled, config, lim


class StepCallback:
    """:func:`rows_glue` inside MuJoCo's physics step, for one structure's rigs: while
    entered (``with``), numba's compiled glue is ``mjcb_control``, so that every ``mj_step``
    of the process writes the motor and air ctrls from the state at its start, as the glue
    before the step does (the callback runs after the velocity stage, before the
    actuators read ``ctrl``: the same state, the same IEEE operations, the same floats).
    A ``mujoco.batch`` can then roll a log out in one call, without a Python step.

    The callback is the process's (MuJoCo has one, for every model and thread): entering
    refuses if one is installed. While entered, a model stepped anywhere in the process
    whose ``nq, nv, nu`` differ from ``data``'s model's is left untouched (the callback
    reads them from the stepped ``mjModel``'s first words and returns); one of the same
    sizes is not told apart and gets this glue, so no other model of those sizes may be
    stepped meanwhile. The callback writes only the ``ctrl`` of the ``mjData`` it is
    called with (a batch's threads each step their own).

    Parameters
    ----------
    idx
        The model's addresses.
    vmax
        The motors' voltage limits [pitch, yaw], V.
    data
        An ``MjData`` of the model: its struct's array offsets, and its model's sizes.

    Raises
    ------
    StructLayoutError
        The ``mjModel`` or ``mjData`` struct is not laid out as the callback reads it.
    """

    def __init__(self, idx: ModelIndex, vmax: np.ndarray, data: mujoco.MjData) -> None:
        if not AVAILABLE:
            raise ImportError("the step callback needs numba: pip install heli2dof[fast]")
        hi = np.asarray(vmax, dtype=float).reshape(2)
        self.lim = np.array([-hi[0], hi[0], -hi[1], hi[1]])
        self.plan = plan_of(idx)
        self.sizes = _check_model(data.model)
        self.offsets = _data_offsets(data)

    def __enter__(self) -> StepCallback:
        if mujoco.get_mjcb_control() is not None:
            raise RuntimeError("another mjcb_control is installed")
        compiled, config, lim = _callback()
        config[_NQ:_OFF] = self.sizes
        config[_OFF:_SPAN] = self.offsets
        config[_SPAN] = max(self.offsets) + 1
        config[_PLAN:] = self.plan
        lim[0] = self.lim
        config[_ARMED] = 1
        mujoco.set_mjcb_control(compiled.ctypes)
        return self

    def __exit__(self, *exc: object) -> None:
        _, config, _ = _callback()
        config[_ARMED] = 0
        mujoco.set_mjcb_control(None)
