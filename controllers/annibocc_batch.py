"""ANNIBOCC for N rigs at once: the readable numpy form of the law.

Zhao et al. (2023), eqs. (16), (26), (27) (derivation in :mod:`controllers.annibocc`), with
the equations of :mod:`controllers.annibocc_law` and :func:`controllers.model.eq7` applied
to arrays that hold one entry per rig: states (N, 4) -> u_d (N, 2), weights (N, n, 2). All
rigs share one nominal model (the controller's belief); their plants may differ. The
single-rig :class:`controllers.ANNIBOCC` keeps its state in one rig of this class and runs
the same functions on floats (or compiled); it agrees with this class to round-off (a test
holds them to 1e-12).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers import _annibocc_kernel
from controllers.annibocc_law import (
    DIAGNOSTICS,
    ANNIBOCCGains,
    control_input,
    law_constants,
    lyapunov,
    tracking_errors,
)
from controllers.base import ControlOutput, Reference, check_dt, json_ready
from controllers.errors import ConstraintBreach, NonFiniteOutput
from controllers.model import HeliModel, eq7

__all__ = ["BatchANNIBOCC"]


#: Exponents are clamped to [EXP_FLOOR, 0] before ``exp``: below about -708 numpy's SIMD
#: ``exp`` takes a scalar slow path (subnormal results) that costs 7-40x; ``exp(-700)``
#: (1e-304) is then subtracted, so a clamped node contributes exactly 0 (the single-rig
#: path gives at most 1e-304 there; exactly 0 below -745).
EXP_FLOOR = -700.0
_EXP_FLOOR_VALUE = float(np.exp(EXP_FLOOR))
#: Largest m*n*k of one exponent matrix product. OpenBLAS runs smaller GEMMs on the calling
#: thread (its threshold is 4 * 65536); bigger ones wake its worker threads, which then
#: busy-wait for milliseconds and steal the cores from MuJoCo's rollout pool (measured: the
#: physics step of 1024 rigs 1.5x slower on 2 cores). So the product is done in row blocks.
GEMM_SINGLE_THREAD_WORK = 200_000


class BatchANNIBOCC:
    """ANNIBOCC over ``n_rigs`` rigs.

    Parameters
    ----------
    model
        Nominal model shared by all rigs (fixed at construction).
    dt
        Control period, s.
    n_rigs
        Number of rigs N.
    rng
        Optional generator for random RBF centres (shared by all rigs).
    initial_weights
        W(0), shape (n, 2) (same for every rig) or (N, n, 2); ``None`` = zeros.
    backend
        ``"numpy"``, ``"numba"`` (the weight update fused into one compiled pass; needs the
        ``fast`` extra) or ``"auto"`` (default: numba where installed). Both give the same
        weights bit for bit.
    **gains
        Fields of :class:`~controllers.annibocc_law.ANNIBOCCGains`; unknown keywords raise
        ``TypeError``.

    Notes
    -----
    A step is a fixed sequence of whole-array operations: the RBF exponents of all rigs as
    one (N, 17) x (17, n) matrix product into a preallocated buffer, one in-place ``exp``,
    ``W^T S`` as one batched matrix product, the equations of
    :mod:`controllers.annibocc_law` on (N,) vectors and the weight update in place.
    ``weights`` is an (N, n, 2) view of an (N, 2, n) store (so that the per-node loops run
    over contiguous memory).
    """

    name = "annibocc"

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, *,
                 rng: np.random.Generator | None = None,
                 initial_weights: np.ndarray | None = None, backend: str = "auto",
                 **gains: Any) -> None:
        self.backend = _annibocc_kernel.resolve_backend(backend)
        if int(n_rigs) < 1:
            raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
        self.model = model
        self.dt = check_dt(dt)
        self.n_rigs = int(n_rigs)
        self.gains = ANNIBOCCGains(**gains)
        self.constants = law_constants(model, self.gains, self.dt)
        self.network = self.gains.network(model, rng)
        n = self.network.n
        shape = (self.n_rigs, n, 2)
        w0 = np.zeros(shape) if initial_weights is None else np.array(initial_weights, float)
        if w0.shape not in (shape, shape[1:]):
            raise ValueError(f"initial_weights must have shape {shape[1:]} or {shape}, got "
                             f"{w0.shape}")
        self._w0 = np.broadcast_to(w0, shape).copy()
        nr = self.n_rigs
        self._wt = np.empty((nr, 2, n))              # W stored as (N, 2, n)
        self._wt.transpose(0, 2, 1)[...] = self._w0
        self.u_prev = np.zeros((nr, 2))
        d = self.network.dim
        self._feat = np.empty((nr, 2 * d + 1))       # [zeta, zeta*zeta, 1] per rig
        self._feat[:, 2 * d] = 1.0
        self._feat_t = np.ascontiguousarray(self.network.features.T)  # (2d+1, n)
        self._s = np.empty((nr, n))                  # S(zeta) per rig
        rows = max(1, GEMM_SINGLE_THREAD_WORK // (n * (2 * d + 1)))
        self._blocks = [slice(i, min(i + rows, nr)) for i in range(0, nr, rows)]
        self._tmp = (np.empty((nr, 2, n)) if self.backend == "numpy"  # S z2^T scratch
                     else None)

    @property
    def weights(self) -> np.ndarray:
        """W of every rig, shape (N, n, 2) (a view: writing to it changes the weights)."""
        return self._wt.transpose(0, 2, 1)

    @weights.setter
    def weights(self, value: np.ndarray) -> None:
        self._wt.transpose(0, 2, 1)[...] = value

    def reset(self) -> None:
        """Every rig's W back to W(0) and its previous input to 0."""
        self.weights[...] = self._w0
        self.u_prev[...] = 0.0

    def step(self, t: float, x: np.ndarray, reference: Reference, *,
             name_rig: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """One step for all rigs: ``(u_d (N, 2), diagnostics (N, 17))``, both new arrays.

        ``x`` is a float (N, 4) array, checked finite; the diagnostics are packed as
        :data:`~controllers.annibocc_law.DIAGNOSTICS`. ``name_rig=False`` leaves the rig out
        of a :class:`ConstraintBreach` (the single-rig controller). On an error nothing is
        committed.
        """
        if not np.isfinite(x).all():
            raise NonFiniteOutput(self.name, "measured_state", t)
        k, g = self.constants, self.gains
        z1, alpha, z2, alpha_dot = tracking_errors(g.c1, x[:, :2], x[:, 2:], reference.y_d,
                                                   reference.yd_dot, reference.yd_ddot)
        bad = np.abs(z1) >= g.k_a
        if bad.any():
            rig, axis = np.argwhere(bad)[0]
            raise ConstraintBreach(int(axis), float(z1[rig, axis]), float(g.k_a[axis]), t,
                                   rig=int(rig) if name_rig else None)

        # S(zeta) of every rig: exponents P_j . [zeta, zeta^2, 1] as one matrix product.
        feat, s = self._feat, self._s
        feat[:, 0:4] = x
        feat[:, 4:6] = alpha_dot
        feat[:, 6:8] = self.u_prev
        np.multiply(feat[:, :8], feat[:, :8], out=feat[:, 8:16])
        for blk in self._blocks:                  # row blocks: see GEMM_SINGLE_THREAD_WORK
            np.matmul(feat[blk], self._feat_t, out=s[blk])
        np.clip(s, EXP_FLOOR, 0.0, out=s)
        np.exp(s, out=s)
        np.subtract(s, _EXP_FLOOR_VALUE, out=s)
        nn = np.vecdot(self._wt, s[:, None, :])                         # W^T S, (N, 2)

        # F, M of eq. (7) and u_d of (26), per rig on (N,) vectors.
        th = x[:, 0]
        f0, f1, m00, m01, m10, m11 = eq7(k, np.sin(th), np.cos(th), x[:, 2], x[:, 3])
        z1p, z1y, z2p, z2y = z1[:, 0], z1[:, 1], z2[:, 0], z2[:, 1]
        vp, vy, u0, u1 = control_input(k, z1p, z1y, z2p, z2y, f0, f1, m00, m01, m10, m11,
                                       nn[:, 0], nn[:, 1])
        u_d = np.stack([u0, u1], axis=1)
        if not np.isfinite(u_d).all():
            raise NonFiniteOutput(self.name, "u_d", t)

        # W(k+1) = W * decay + S (gain z2)^T, in place (forward Euler of (27)).
        wt = self._wt
        b = k.gain * z2
        if self.backend == "numba":
            w_norm = np.empty(self.n_rigs)
            _annibocc_kernel.batch_weight_update(wt, s, b, k.decay, w_norm)
        else:
            tmp = self._tmp
            if g.sigma:
                np.multiply(wt, k.decay, out=wt)
            np.multiply(s[:, None, :], b[:, :, None], out=tmp)
            np.add(wt, tmp, out=wt)
            flat = wt.reshape(self.n_rigs, -1)
            w_norm = np.sqrt(np.vecdot(flat, flat))
        self.u_prev[...] = u_d
        diag = np.empty((self.n_rigs, DIAGNOSTICS.size))
        diag[:, 0:2] = z1
        diag[:, 2:4] = z2
        diag[:, 4:6] = alpha
        diag[:, 6:8] = alpha_dot
        diag[:, 8] = vp
        diag[:, 9] = vy
        diag[:, 10:12] = nn
        diag[:, 12:14] = z1 / g.k_a
        diag[:, 14] = w_norm
        diag[:, 15] = lyapunov(k, z1p, z1y, z2p, z2y)
        diag[:, 16] = 0.5 * w_norm * w_norm / k.gamma
        return u_d, diag

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs.

        Parameters
        ----------
        t
            Time, s.
        measured_state
            States, shape (N, 4): ``[theta, psi, theta_dot, psi_dot]`` per rig.
        reference
            A :class:`Reference` whose arrays have shape (2,) (shared) or (N, 2).

        Returns
        -------
        ControlOutput
            ``u_d`` of shape (N, 2); the diagnostics of
            :data:`~controllers.annibocc_law.DIAGNOSTICS`, one row per rig (``z1, z2, alpha,
            alpha_dot, v, nn_output, z1_over_ka`` (N, 2), ``w_norm, V, V_w`` (N,)). All are
            new arrays (the controller keeps no reference to them).
        """
        x = np.asarray(measured_state, dtype=float)
        if x.shape != (self.n_rigs, 4):
            raise ValueError(f"measured_state must have shape ({self.n_rigs}, 4), got {x.shape}")
        u_d, diag = self.step(t, x, reference)
        return ControlOutput(u_d, DIAGNOSTICS.unpack(diag))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({"name": self.name, "dt": self.dt, "n_rigs": self.n_rigs,
                           **self.gains.as_dict(), "rbf": self.network.describe()})
