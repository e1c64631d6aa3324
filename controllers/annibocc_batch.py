"""ANNIBOCC for N rigs at once: the law of :mod:`controllers.annibocc`, vectorised.

Zhao et al. (2023), eqs. (16), (26), (27), exactly as in :class:`controllers.annibocc.ANNIBOCC`
(same gains, same consistent-sign adaptive law, same forward-Euler discretisation), with the
state of every rig as one row: states (N, 4) -> u_d (N, 2), weights (N, n, 2). All rigs share
one nominal model (the controller's belief); their plants may differ. Agrees with the
single-rig class to round-off (a test holds them to 1e-12).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers import _annibocc_kernel
from controllers.annibocc import ANNIBOCCGains
from controllers.base import ControlOutput, Reference, check_dt, json_ready
from controllers.errors import ConstraintBreach, NonFiniteOutput
from controllers.model import HeliModel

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
        Nominal model shared by all rigs.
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
        Fields of :class:`~controllers.annibocc.ANNIBOCCGains`; unknown keywords raise
        ``TypeError``.

    Notes
    -----
    A step is a fixed sequence of whole-array operations into preallocated buffers: the
    RBF exponents of all rigs as one (N, 17) x (17, n) matrix product, one in-place
    ``exp``, ``W^T S`` as one batched matrix product, the closed-form 2x2 algebra on (N,)
    vectors and the weight update in place. ``weights`` is an (N, n, 2) view of an
    (N, 2, n) store (so that the per-node loops run over contiguous memory).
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
        self.network = self.gains.network(model, rng)
        n = self.network.n
        shape = (self.n_rigs, n, 2)
        w0 = np.zeros(shape) if initial_weights is None else np.array(initial_weights, float)
        self._w0 = np.broadcast_to(w0, shape).copy()
        self._sign = 1.0 if self.gains.adaptive_law == "consistent" else -1.0
        nr = self.n_rigs
        self._wt = np.empty((nr, 2, n))              # W stored as (N, 2, n)
        self._wt.transpose(0, 2, 1)[...] = self._w0
        self.u_prev = np.zeros((nr, 2))
        d = self.network.dim
        self._feat = np.empty((nr, 2 * d + 1))       # [zeta, zeta*zeta, 1] per rig
        self._feat[:, 2 * d] = 1.0
        self._feat_t = np.ascontiguousarray(self.network._features.T)  # (2d+1, n)
        self._s = np.empty((nr, n))                  # S(zeta) per rig
        rows = max(1, GEMM_SINGLE_THREAD_WORK // (n * (2 * d + 1)))
        self._blocks = [slice(i, min(i + rows, nr)) for i in range(0, nr, rows)]
        self._tmp = (np.empty((nr, 2, n)) if self.backend == "numpy"  # S z2^T scratch
                     else None)
        self._consts: tuple[Any, ...] | None = None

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

    def _check(self, z1: np.ndarray, t: float) -> None:
        ka = self.gains.k_a
        bad = np.abs(z1) >= ka[None, :]
        if bad.any():
            rig, axis = np.argwhere(bad)[0]
            raise ConstraintBreach(int(axis), float(z1[rig, axis]), float(ka[axis]), t,
                                   rig=int(rig))

    def _constants(self) -> tuple[Any, ...]:
        """Model and gain constants (rebuilt if ``model`` or ``gains`` are replaced)."""
        if self._consts is None or self._consts[0] is not self.model \
                or self._consts[1] is not self.gains:
            m, g = self.model, self.gains
            kmat = m.K
            mL2 = m.m * m.L**2
            gdt = self.dt * float(g.gamma)
            self._consts = (m, g, m.a1, mL2, m.m * m.g * m.L, m.Dp, m.Dy, m.Jy,
                            kmat[0, 0] / m.a1, kmat[0, 1] / m.a1, kmat[1, 0], kmat[1, 1],
                            1.0 / m.kappa, 1.0 - gdt * float(g.sigma), gdt * self._sign)
        return self._consts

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
            ``u_d`` of shape (N, 2); diagnostics ``z1, z2, alpha, v, nn_output`` (N, 2) and
            ``w_norm`` (N,). All are new arrays (the controller keeps no reference to them).
        """
        x = np.asarray(measured_state, dtype=float)
        if x.shape != (self.n_rigs, 4):
            raise ValueError(f"measured_state must have shape ({self.n_rigs}, 4), got {x.shape}")
        if not np.isfinite(x).all():
            raise NonFiniteOutput(self.name, "measured_state", t)
        g = self.gains
        (_, _, a1, mL2, mgL, dp, dy, jy, m00, m01, kyp, kyy, inv_kappa, decay,
         gain) = self._constants()
        x1, x2 = x[:, :2], x[:, 2:]
        z1 = x1 - reference.y_d
        self._check(z1, t)
        alpha = reference.yd_dot - g.c1 * z1
        z2 = x2 - alpha
        alpha_dot = reference.yd_ddot - g.c1 * (x2 - reference.yd_dot)

        # S(zeta) of every rig: exponents P_j . [zeta, zeta^2, 1] as one matrix product.
        feat, s = self._feat, self._s
        feat[:, 0:4] = x
        feat[:, 4:6] = alpha_dot
        feat[:, 6:8] = self.u_prev
        np.multiply(feat[:, :8], feat[:, :8], out=feat[:, 8:16])
        feat_t = self._feat_t
        for blk in self._blocks:                  # row blocks: see GEMM_SINGLE_THREAD_WORK
            np.matmul(feat[blk], feat_t, out=s[blk])
        np.clip(s, EXP_FLOOR, 0.0, out=s)
        np.exp(s, out=s)
        np.subtract(s, _EXP_FLOOR_VALUE, out=s)
        nn = np.vecdot(self._wt, s[:, None, :])                         # W^T S, (N, 2)

        # F, M of eq. (7) and the closed-form 2x2 solve of (26), per rig on (N,) vectors.
        th, thd, psd = x[:, 0], x[:, 2], x[:, 3]
        sn, cs = np.sin(th), np.cos(th)
        fp = (-mgL * cs - dp * thd - mL2 * psd**2 * sn * cs) / a1
        b1 = jy + mL2 * cs**2
        fy = (-dy * psd + 2.0 * mL2 * psd * thd * sn * cs) / b1
        m10 = kyp / b1
        m11 = kyy / b1
        z1p, z1y = z1[:, 0], z1[:, 1]
        ka2 = g.k_a * g.k_a
        rp = g.c2[0] * z2[:, 0] + fp + z1p / (ka2[0] - z1p * z1p) + nn[:, 0]
        ry = g.c2[1] * z2[:, 1] + fy + z1y / (ka2[1] - z1y * z1y) + nn[:, 1]
        lam = g.lam
        a = m00 * m00 + m01 * m01 + lam
        b = m00 * m10 + m01 * m11
        d = m10 * m10 + m11 * m11 + lam
        k = -inv_kappa / (a * d - b * b)
        v0 = k * (d * rp - b * ry)
        v1 = k * (a * ry - b * rp)
        u_d = np.empty((self.n_rigs, 2))
        np.multiply(m00, v0, out=u_d[:, 0])
        u_d[:, 0] += m10 * v1
        np.multiply(m01, v0, out=u_d[:, 1])
        u_d[:, 1] += m11 * v1
        if not np.isfinite(u_d).all():
            raise NonFiniteOutput(self.name, "u_d", t)

        # W(k+1) = W * (1 - dt Gamma sigma) + S (dt Gamma sign z2)^T, in place.
        wt = self._wt
        if self.backend == "numba":
            w_norm = np.empty(self.n_rigs)
            _annibocc_kernel.batch_weight_update(wt, s, gain * z2, decay, w_norm)
        else:
            tmp = self._tmp
            if g.sigma:
                np.multiply(wt, decay, out=wt)
            np.multiply(s[:, None, :], (gain * z2)[:, :, None], out=tmp)
            np.add(wt, tmp, out=wt)
            flat = wt.reshape(self.n_rigs, -1)
            w_norm = np.sqrt(np.vecdot(flat, flat))
        self.u_prev[...] = u_d
        return ControlOutput(u_d, {
            "z1": z1, "z2": z2, "alpha": alpha, "v": np.stack([v0, v1], axis=1),
            "nn_output": nn, "w_norm": w_norm,
        })

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({"name": self.name, "dt": self.dt, "n_rigs": self.n_rigs,
                           **self.gains.as_dict(), "rbf": self.network.describe()})
