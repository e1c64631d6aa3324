"""The physical log simulator's per-physics-step glue, fused into one call.

Before every physics step of a physical batch, :meth:`~.simulate.LogSimulator._run_physical`
does what :meth:`Twin.step <twin.plant.twin.Twin.step>` does for one rig: the gear follower
``drive + slack``, clamped to the voltage limits, into each motor's ``ctrl``, and
:func:`~twin.plant.model_builder.set_air_ctrl` (thrust, drag and reverse thrust from the
rotors' ``w|w|``, the beam's air drag from its hinges' ``q'|q'|``). Written with numpy
column views that is about 20 array calls a step, each a microsecond or more of interpreter
and dispatch: on a batch of one set, three times the physics step itself.

:class:`PhysicalGlue` does the same in one call: a loop over the sets compiled with numba
where it is installed (the ``fast`` extra), else the same arithmetic in 8 numpy calls on
the whole batch. Both give exactly the floats of the column-view code: the same IEEE
operations in the same order (``w * |w|``, ``(a - |a|) * 0.5``, ``max`` then ``min`` with
NaN kept), no fast-math (``tests/test_calibration_physical.py`` holds the simulator equal
to the twin bit for bit on either path).
"""

from __future__ import annotations

import numpy as np

from twin.plant.model_builder import ModelIndex

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "PhysicalGlue"]

#: numba is installed: :class:`PhysicalGlue` runs its compiled loop by default.
AVAILABLE = numba is not None


def _glue_loop(qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, lo: np.ndarray,
               hi: np.ndarray, gear: np.ndarray, air: np.ndarray) -> None:
    """The glue of every set (rows of ``qpos``, ``qvel``, ``ctrl``), one scalar at a time.

    ``gear``: (G, 3) qpos drive, qpos slack and ctrl motor of each gear channel (G = 0
    without backlash), ``lo``, ``hi``: (K, G) its clamp; ``air``: (2, 7) per rotor k the
    qvel of its spin, the ctrls of its thrust, drag and reverse thrust, the qvel of hinge k
    and the ctrl of its air drag, and a spare."""
    for i in range(qpos.shape[0]):
        for c in range(gear.shape[0]):
            t = qpos[i, gear[c, 0]] + qpos[i, gear[c, 1]]
            if t < lo[i, c]:            # np.maximum: a NaN stays NaN
                t = lo[i, c]
            if t > hi[i, c]:            # np.minimum
                t = hi[i, c]
            ctrl[i, gear[c, 2]] = t
        for k in range(2):
            w = qvel[i, air[k, 0]]
            a = w * abs(w)
            ctrl[i, air[k, 1]] = a
            ctrl[i, air[k, 2]] = a
            ctrl[i, air[k, 3]] = (a - abs(a)) * 0.5
            v = qvel[i, air[k, 4]]
            ctrl[i, air[k, 5]] = v * abs(v)


_glue_compiled = (numba.njit(cache=True, nogil=True)(_glue_loop) if AVAILABLE else None)


class PhysicalGlue:
    """The per-physics-step glue of one physical batch (:mod:`module docs <._glue>`).

    Parameters
    ----------
    idx
        The model's addresses.
    lo, hi
        (K, 2) the voltage clamp of each set's motors, V.
    compiled
        Use the numba loop (default: where numba is installed).
    """

    def __init__(self, idx: ModelIndex, lo: np.ndarray, hi: np.ndarray, *,
                 compiled: bool | None = None) -> None:
        self.compiled = AVAILABLE if compiled is None else bool(compiled)
        if self.compiled and not AVAILABLE:
            raise ImportError("the compiled glue needs numba: pip install heli2dof[fast]")
        if idx.drive is None:
            self.gear = np.zeros((0, 3), dtype=np.int64)
        else:
            self.gear = np.array(list(zip(idx.drive, idx.slack, idx.motor, strict=True)),
                                 dtype=np.int64)
        self.air = np.array([(idx.spin[k], idx.aero[2 * k], idx.aero[2 * k + 1],
                              idx.reverse[k], idx.dof[k], idx.air[k], 0) for k in (0, 1)],
                            dtype=np.int64)
        self.lo = np.ascontiguousarray(lo, dtype=float)
        self.hi = np.ascontiguousarray(hi, dtype=float)
        # the numpy path's gathers: hinge and spin speeds, where each w|w| goes
        self._speeds = [*idx.spin, *idx.dof]
        self._into = [idx.aero[0], idx.aero[1], idx.aero[2], idx.aero[3], idx.air[0],
                      idx.air[1]]
        self._from = [0, 0, 1, 1, 2, 3]
        self._reverse = list(idx.reverse)

    def __call__(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        """Write the motors' and the air actuators' ctrls of every set from its state."""
        if self.compiled:
            _glue_compiled(qpos, qvel, ctrl, self.lo, self.hi, self.gear, self.air)
            return
        if len(self.gear):
            tau = qpos[:, self.gear[:, 0]] + qpos[:, self.gear[:, 1]]
            np.maximum(tau, self.lo, out=tau)
            np.minimum(tau, self.hi, out=tau)
            ctrl[:, self.gear[:, 2]] = tau
        a = qvel[:, self._speeds]
        a *= np.abs(a)
        ctrl[:, self._into] = a[:, self._from]
        ctrl[:, self._reverse] = (a[:, :2] - np.abs(a[:, :2])) * 0.5
