"""Preallocated per-step buffers of a closed-loop run.

The control loop writes one row per step into fixed numpy arrays (no allocation on the
hot path); recorders read finished rows in batches from another thread, and the summary
is computed from them afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RunLog"]

#: Names of the two-element-per-step signals and their units (for recorders).
VECTOR_SIGNALS: dict[str, str] = {
    "state_true": "rad, rad/s",   # [theta, psi, theta_dot, psi_dot] (4)
    "state_measured": "rad, rad/s",
    "y_d": "rad",
    "yd_dot": "rad/s",
    "yd_ddot": "rad/s^2",
    "u_d": "V",
    "u_sent": "V",
    "tau": "V",
}


@dataclass
class RunLog:
    """Buffers for ``capacity`` control steps.

    Attributes
    ----------
    t
        Step time, s (rig timestamp of the sample the command was computed from).
    state_true, state_measured
        (N, 4) true and measured [theta, psi, theta_dot, psi_dot].
    y_d, yd_dot, yd_ddot
        (N, 2) reference and its derivatives.
    u_d
        (N, 2) the controller's desired voltages, V.
    u_sent
        (N, 2) the voltages the HAL sent after its safety layer, V.
    tau
        (N, 2) voltages applied by the rig during the period that started at ``t``, V.
    seq
        (N,) rig sequence numbers.
    compute_s, period_s
        (N,) controller compute time and loop period, s.
    flags
        Named (N,) boolean arrays (``saturated``, ``watchdog``, ...).
    diagnostics
        Named controller diagnostics, (N,) or (N, k) arrays, created on first use.
    """

    capacity: int
    t: np.ndarray = field(init=False)
    state_true: np.ndarray = field(init=False)
    state_measured: np.ndarray = field(init=False)
    y_d: np.ndarray = field(init=False)
    yd_dot: np.ndarray = field(init=False)
    yd_ddot: np.ndarray = field(init=False)
    u_d: np.ndarray = field(init=False)
    u_sent: np.ndarray = field(init=False)
    tau: np.ndarray = field(init=False)
    seq: np.ndarray = field(init=False)
    compute_s: np.ndarray = field(init=False)
    period_s: np.ndarray = field(init=False)
    flags: dict[str, np.ndarray] = field(init=False, default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(init=False, default_factory=dict)
    n: int = field(init=False, default=0)
    #: (N, size) store of packed diagnostics; ``diagnostics`` then holds column views of it.
    _packed: np.ndarray | None = field(init=False, default=None, repr=False)
    _packed_layout: object = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        c = self.capacity
        self.t = np.full(c, np.nan)
        self.state_true = np.full((c, 4), np.nan)
        self.state_measured = np.full((c, 4), np.nan)
        for name in ("y_d", "yd_dot", "yd_ddot", "u_d", "u_sent", "tau"):
            setattr(self, name, np.full((c, 2), np.nan))
        self.seq = np.zeros(c, dtype=np.int64)
        self.compute_s = np.full(c, np.nan)
        self.period_s = np.full(c, np.nan)

    def flag(self, name: str) -> np.ndarray:
        """The (N,) boolean array of flag ``name`` (created on first use)."""
        arr = self.flags.get(name)
        if arr is None:
            arr = self.flags[name] = np.zeros(self.capacity, dtype=bool)
        return arr

    def put_diagnostics(self, k: int, diagnostics: dict[str, object]) -> None:
        """Store step ``k``'s controller diagnostics (arrays created on first use).

        Diagnostics packed in one flat array (:class:`controllers.base.PackedDiagnostics`)
        are stored with a single row copy; ``diagnostics[name]`` are then column views.
        """
        layout = getattr(diagnostics, "layout", None)
        if layout is not None:
            if self._packed is None and not self.diagnostics:
                self._packed = np.full((self.capacity, layout.size), np.nan)
                self._packed_layout = layout
                for key, (offset, n) in layout.index.items():
                    self.diagnostics[key] = (self._packed[:, offset] if n == 0
                                             else self._packed[:, offset:offset + n])
            if layout is self._packed_layout:
                self._packed[k] = diagnostics.packed
                return
        store = self.diagnostics
        for key, value in diagnostics.items():
            arr = store.get(key)
            if arr is None:
                shape = np.shape(value)
                arr = store[key] = np.full((self.capacity, *shape), np.nan)
            arr[k] = value

    def view(self, name: str) -> np.ndarray:
        """The filled rows of buffer ``name`` (a signal, flag or diagnostic)."""
        if name in self.diagnostics:
            return self.diagnostics[name][: self.n]
        if name in self.flags:
            return self.flags[name][: self.n]
        return getattr(self, name)[: self.n]
