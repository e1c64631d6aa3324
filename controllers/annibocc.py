r"""ANNIBOCC: adaptive NN control with input backlash and output constraints.

Zhao, He, Yang, Li (2023), "Adaptive neural network control of an uncertain 2-DOF
helicopter system with input backlash and output constraints", section 3: errors (16),
barrier Lyapunov function (20)-(22), control law (26), adaptive law (27), proof (28)-(29).
Defaults are the simulation values of section 4.1.

Control law
-----------
With ``x1 = [theta, psi]``, ``x2 = [theta_dot, psi_dot]`` and reference ``y_d``::

    z1 = x1 - y_d                                    (16)
    alpha = -c1 z1 + yd_dot                          (16)
    z2 = x2 - alpha                                  (16)
    alpha_dot = -c1 (x2 - yd_dot) + yd_ddot          (exact: c1 is constant, z1_dot = x2 - yd_dot)
    zeta = [x1, x2, alpha_dot, u_d(k-1)]             (8 values; u_d of the previous step)
    v = -(1/kappa) (M M^T + lambda I)^-1 (c2 z2 + F + [z1_i/(k_a_i^2 - z1_i^2)] + W^T S(zeta))
                                                     (26)
    u_d = M^T v

``F``, ``M`` and ``kappa`` come from the *nominal* :class:`~controllers.model.HeliModel`
passed to the constructor (the controller's belief, not the plant). The 2x2 inverse is in
closed form.

Adaptive law: the sign of (27)
------------------------------
The print says ``W_dot = -Gamma (z2^T S + sigma W)``. Put ``W = W~ + W*`` (``W~`` the weight
error, ``W*`` the ideal weights of (24)). Substituting (26) into (19) gives
``z2_dot = -c2 z2 - [z1/(k_a^2-z1^2)] - W~^T S + eps``, so ``z2^T z2_dot`` contains
``-z2^T W~^T S = -tr(W~^T S z2^T)``. The weight part of (28) contributes
``tr(W~^T Gamma^-1 W~_dot) = tr(W~^T Gamma^-1 W_dot)``. The two cancel only if
``Gamma^-1 W_dot`` contains ``+S z2^T``::

    W_dot = Gamma (S(zeta) z2^T - sigma W)           ("consistent", the default)

which leaves ``-sigma tr(W~^T W)``, the leakage term used in (29). The printed sign
(``adaptive_law="as_printed"``: ``W_dot = -Gamma (S z2^T + sigma W)``) instead doubles the
cross term, ``-2 tr(W~^T S z2^T)``, which has no sign, so (29) does not follow. (29) also
writes ``log c1i`` where ``c1i`` is meant; that is cosmetic.

Discretisation: forward Euler at the control period,
``W(k+1) = W(k) + dt * W_dot(S(zeta_k), z2_k, W(k))``; ``u_d(k)`` uses ``W(k)``.

Output constraint ``k_a``
-------------------------
The paper does not give ``k_a``. Default ``k_a = [0.1, 0.1]`` rad (5.7 deg): about 30x the
few-mrad errors of the paper's simulation, so the barrier does not distort the nominal
tracking (at ``|z1| = 3 mrad`` the barrier term is 0.3 1/rad against ``c2 z2`` terms of
order 1), yet tight enough to matter on the rig (about half the 20 deg yaw amplitude of the
paper's reference, well inside the +-40.5 deg pitch stops). ``|z1_i| >= k_a_i`` raises
:class:`~controllers.errors.ConstraintBreach` before any division; the reference must
therefore start within ``k_a`` of the measured output (smooth steps accordingly).

RBF input
---------
``rbf_input="raw"`` feeds ``zeta`` as printed. On the ``paper`` preset ``u_d`` reaches order
10^2 V, so with centres +-1 and b = 2 every Gaussian is ~exp(-2500) = 0 and the network is
inert: tracking then comes from the c1/c2/barrier terms alone. ``rbf_input="normalised"``
divides ``zeta`` component-wise by ``rbf_scale`` before the Gaussians; the default scale is
``[0.5, 0.5, 1, 1, 1, 1, u_s, u_s]`` (rad, rad/s, rad/s^2, V) with
``u_s = |gravity_voltage(0)| / kappa`` of the nominal model (the ``u_d`` that holds the beam
level, about 85 V on ``paper``, 15 V on ``quanser-heli``).

Gains for the Quanser rig
-------------------------
The paper's gains assume an unsaturated amplifier. On ``quanser-heli`` (+-24 V / +-15 V) they
keep the constraint but drive tau bang-bang between the limits. :data:`QUANSER_HELI_GAINS`
(``make_controller("annibocc", model, dt, **QUANSER_HELI_GAINS)``) is a set tuned on the twin
for that rig by ``python tools/tune_annibocc.py``; its figures are in the constant's comment.

Diagnostics
-----------
``z1, z2, alpha, alpha_dot, v, nn_output`` (``W^T S``), ``z1_over_ka`` (2 each),
``w_norm`` (Frobenius norm of W), ``V`` = the computable Lyapunov function (22)
``1/2 sum log(k_a^2/(k_a^2-z1^2)) + 1/2 z2^T z2`` (without any weight term), and
``V_w`` = ``1/2 tr(W^T Gamma^-1 W)`` (the weight term of (28) with ``W*`` unknown, set to 0).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from controllers import _annibocc_kernel
from controllers.base import (
    ControlOutput,
    DiagnosticsLayout,
    PackedDiagnostics,
    Reference,
    as_pair,
    check_dt,
    json_ready,
    pair_floats,
    state_floats,
)
from controllers.errors import ConstraintBreach, NonFiniteOutput
from controllers.model import HeliModel
from controllers.rbf import (
    PAPER_INPUT_DIM,
    PAPER_NODES,
    PAPER_WIDTH,
    RBFNetwork,
    hypercube_centres,
)

__all__ = ["ANNIBOCC", "ANNIBOCCGains", "DEFAULT_K_A", "GAIN_SETS", "QUANSER_HELI_GAINS",
           "default_rbf_scale"]

log = logging.getLogger(__name__)

DEFAULT_K_A = (0.1, 0.1)
"""Default output-error bound k_a, rad (see module docstring for the choice)."""

# Found by ``python tools/tune_annibocc.py`` (grid + log-space coordinate descent; hard: no
# breach, no early stop, max |error| <= 1.5 deg on the nominal rig and on +-20 % perturbed
# plants of seeds 100-102; minimised: input TV + saturation time). On ``quanser-heli``, paper
# reference, 10 s, k_a = 0.1 rad (pitch / yaw):
#   max |error| 0.73 / 0.99 deg, RMS 0.21 / 0.62 deg, TV 94 / 262 V, 0 breaches, 0 % saturated
#   (paper gains: 0.27 / 0.26 deg, TV 14341 / 13803 V, 33 / 5 % saturated;
#    LQR+I: 0.38 / 1.09 deg, TV 309 / 448 V).
# 25 s: 0.73 / 0.99 deg, TV 201 / 638 V. +-20 % plants, seeds 0-4 (not seen by the search):
# 0 breaches, max |error| <= 1.24 deg pitch, <= 1.84 deg yaw (seed 4; others <= 1.19 deg).
QUANSER_HELI_GAINS: dict[str, Any] = {"c1": (40.0, 7.071), "c2": (10.0, 10.0), "lam": 0.3}
"""ANNIBOCC gains for ``quanser-heli`` (+-24 V / +-15 V); other gains stay at the paper's."""

GAIN_SETS: dict[str, dict[str, Any]] = {"paper": {}, "quanser-heli": QUANSER_HELI_GAINS}
"""Named ANNIBOCC gain sets (``paper`` = the defaults of section 4.1); CLI choices."""

#: Diagnostics of :meth:`ANNIBOCC.compute`, in packing order (0 = scalar).
DIAGNOSTICS = DiagnosticsLayout([
    ("z1", 2), ("z2", 2), ("alpha", 2), ("alpha_dot", 2), ("v", 2), ("nn_output", 2),
    ("z1_over_ka", 2), ("w_norm", 0), ("V", 0), ("V_w", 0)])

_F64 = np.dtype(np.float64)

Backend = Literal["auto", "numpy", "numba"]
AdaptiveLaw = Literal["consistent", "as_printed"]
RBFInput = Literal["raw", "normalised"]


def default_rbf_scale(model: HeliModel) -> np.ndarray:
    """Default per-component scale of ``zeta`` for ``rbf_input="normalised"``.

    Returns ``[0.5, 0.5, 1, 1, 1, 1, u_s, u_s]`` in (rad, rad, rad/s, rad/s, rad/s^2, rad/s^2,
    V, V), ``u_s = |m g L / Kpp| / kappa`` from the nominal ``model``.
    """
    u_s = abs(model.gravity_voltage(0.0)) / model.kappa
    return np.array([0.5, 0.5, 1.0, 1.0, 1.0, 1.0, u_s, u_s])


@dataclass(frozen=True)
class ANNIBOCCGains:
    """Validated gains of eqs. (16), (26), (27); defaults = paper section 4.1.

    Attributes
    ----------
    k_a
        Output-error bound per axis, rad.
    c1, c2
        Diagonals of the positive-definite gain matrices c1 (1/s) and c2 (1/s).
    gamma
        Adaptation gain Gamma (scalar: Gamma = gamma I), 1.
    sigma
        Leakage sigma, 1.
    lam
        Regulariser lambda of (M M^T + lambda I), (rad/s^2/V)^2.
    nodes
        Number of RBF nodes: at most 256 are vertices of {-1, +1}^8 (the paper's centres);
        more (scaling studies) are drawn uniformly from [-1, 1]^8.
    width
        Gaussian width b (in normalised input units).
    adaptive_law
        ``"consistent"`` (default, derived in the module docstring) or ``"as_printed"``.
    rbf_input
        ``"raw"`` (as printed) or ``"normalised"``.
    rbf_scale
        Scale of ``zeta`` (8,) used when ``rbf_input="normalised"``; ``None`` = the model-derived
        default of :func:`default_rbf_scale`.
    """

    k_a: Any = DEFAULT_K_A
    c1: Any = (100.0, 100.0)
    c2: Any = (150.0, 100.0)
    gamma: float = 3.0
    sigma: float = 0.01
    lam: float = 0.1
    nodes: int = PAPER_NODES
    width: float = PAPER_WIDTH
    adaptive_law: AdaptiveLaw = "consistent"
    rbf_input: RBFInput = "raw"
    rbf_scale: Any = field(default=None)

    def __post_init__(self) -> None:
        for name in ("k_a", "c1", "c2"):
            arr = as_pair(getattr(self, name), name)
            if np.any(arr <= 0) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be positive and finite, got {arr.tolist()}")
            object.__setattr__(self, name, arr)
        for name in ("gamma", "lam"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not float(self.sigma) >= 0:
            raise ValueError(f"sigma must be >= 0, got {self.sigma!r}")
        if self.adaptive_law not in ("consistent", "as_printed"):
            raise ValueError(f"adaptive_law must be 'consistent' or 'as_printed', got "
                             f"{self.adaptive_law!r}")
        if self.rbf_input not in ("raw", "normalised"):
            raise ValueError(f"rbf_input must be 'raw' or 'normalised', got {self.rbf_input!r}")
        if self.rbf_scale is not None:
            s = np.asarray(self.rbf_scale, dtype=float)
            if s.shape != (PAPER_INPUT_DIM,):
                raise ValueError(f"rbf_scale must have shape (8,), got {s.shape}")
            object.__setattr__(self, "rbf_scale", s)

    def network(self, model: HeliModel,
                rng: np.random.Generator | None = None) -> RBFNetwork:
        """The RBF network these gains define (centres deterministic unless ``rng``)."""
        n = int(self.nodes)
        if n > 2**PAPER_INPUT_DIM:
            # More nodes than hypercube vertices (scaling studies only): centres drawn
            # uniformly from [-1, 1]^8, from ``rng`` or a fixed seed so runs repeat.
            gen = rng if rng is not None else np.random.default_rng(0)
            centres = gen.uniform(-1.0, 1.0, size=(n, PAPER_INPUT_DIM))
        else:
            centres = hypercube_centres(n, PAPER_INPUT_DIM, rng)
        if self.rbf_input == "raw":
            scale: np.ndarray | float = 1.0
        else:
            scale = default_rbf_scale(model) if self.rbf_scale is None else self.rbf_scale
        return RBFNetwork(centres, self.width, scale)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return json_ready(asdict(self))


class ANNIBOCC:
    """Adaptive NN backstepping controller of Zhao et al. (2023), one rig.

    Parameters
    ----------
    model
        Nominal model (F, M, kappa of eqs. 7, 1): the controller's belief about the plant.
    dt
        Control period, s.
    rng
        Optional generator for random RBF centres; ``None`` = deterministic centres.
    initial_weights
        W(0), shape (nodes, 2); ``None`` = zeros (paper).
    backend
        ``"numpy"`` (the readable reference path), ``"numba"`` (the fused compiled step of
        :mod:`controllers._annibocc_kernel`, same law to round-off; needs the ``fast``
        extra) or ``"auto"`` (default: numba where installed, else numpy).
    **gains
        Fields of :class:`ANNIBOCCGains` (``k_a``, ``c1``, ``c2``, ``gamma``, ``sigma``,
        ``lam``, ``nodes``, ``width``, ``adaptive_law``, ``rbf_input``, ``rbf_scale``).
        An unknown keyword raises ``TypeError``.
    """

    name = "annibocc"

    def __init__(self, model: HeliModel, dt: float, *, rng: np.random.Generator | None = None,
                 initial_weights: np.ndarray | None = None, backend: Backend = "auto",
                 **gains: Any) -> None:
        self.backend = _annibocc_kernel.resolve_backend(backend)
        self.model = model
        self.dt = check_dt(dt)
        self.gains = ANNIBOCCGains(**gains)
        self.network = self.gains.network(model, rng)
        n = self.network.n
        if initial_weights is None:
            self._w0 = np.zeros((n, 2))
        else:
            self._w0 = np.array(initial_weights, dtype=float)
            if self._w0.shape != (n, 2):
                raise ValueError(f"initial_weights must have shape ({n}, 2), got "
                                 f"{self._w0.shape}")
        g = self.gains
        self._c1, self._c2, self._ka = g.c1, g.c2, g.k_a
        self._ka2 = g.k_a * g.k_a
        self._lam = float(g.lam)
        self._gamma = float(g.gamma)
        self._sigma = float(g.sigma)
        self._sign = 1.0 if g.adaptive_law == "consistent" else -1.0
        self._inv_kappa = 1.0 / model.kappa
        self._zeta = np.zeros(PAPER_INPUT_DIM)
        self._wdot = np.empty((n, 2))
        self._s_col = self.network._out.reshape(n, 1)  # column view of the S buffer
        self._b = np.empty(2)
        self._scalars_of: tuple[Any, ...] | None = None
        #: what the kernel's constants and transposed features were built from
        self._kernel_of: tuple[Any, ...] | None = None
        self.weights = self._w0.copy()
        self.u_prev = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        """W back to W(0); the previous input in zeta back to 0."""
        self.weights[...] = self._w0
        self.u_prev[...] = 0.0

    def weight_rate(self, s: np.ndarray, z2: np.ndarray, weights: np.ndarray,
                    out: np.ndarray | None = None) -> np.ndarray:
        """Adaptive law: ``W_dot`` of the configured sign, shape (n, 2), 1/s per weight unit.

        ``consistent``: ``Gamma (S z2^T - sigma W)``; ``as_printed``: ``-Gamma (S z2^T + sigma W)``.
        """
        if out is None:
            out = np.empty_like(weights)
        np.multiply.outer(s, z2, out=out)
        out *= self._sign
        out -= self._sigma * weights
        out *= self._gamma
        return out

    def _scalars(self) -> tuple[float, ...]:
        """Model and gain constants as Python floats (rebuilt if ``model`` is replaced)."""
        if self._scalars_of is None or self._scalars_of[0] is not self.model \
                or self._scalars_of[1] is not self.gains:
            md, g = self.model, self.gains
            a1 = md.a1
            mL2 = md.m * md.L**2
            self._inv_kappa = 1.0 / md.kappa
            consts = (a1, mL2, md.m * md.g * md.L, md.Dp, md.Dy, md.Jy,
                      md.Kpp / a1, md.Kpy / a1, md.Kyp, md.Kyy,
                      *map(float, g.c1), *map(float, g.c2), *map(float, g.k_a),
                      *map(float, g.k_a * g.k_a), float(g.lam), self._inv_kappa)
            gdt = self.dt * self._gamma
            kernel = (*consts, 1.0 - gdt * self._sigma if self._sigma else 1.0,
                      gdt * self._sign, self._gamma)
            self._kernel_consts = np.array(kernel, dtype=float)
            self._scalars_of = (md, g, tuple(float(c) for c in consts))
        return self._scalars_of[2]

    def _compute_kernel(self, t: float, measured_state: np.ndarray,
                        reference: Reference) -> ControlOutput:
        """:meth:`compute` through the fused numba step (same law, same contracts)."""
        net = self.network
        if self._kernel_of != (self.model, self.gains, net._features):
            self._scalars()
            self._features_t = np.ascontiguousarray(net._features.T)
            self._kernel_of = (self.model, self.gains, net._features)
        x = measured_state
        if type(x) is np.ndarray and x.shape == (4,) and x.dtype is _F64:
            th, ps, thd, psd = x.tolist()   # the kernel checks finiteness (code 4)
        else:
            th, ps, thd, psd = state_floats(x, self.name, t)
        ydp, ydy = pair_floats(reference.y_d)
        vdp, vdy = pair_floats(reference.yd_dot)
        adp, ady = pair_floats(reference.yd_ddot)
        diag = np.empty(DIAGNOSTICS.size)
        code = _annibocc_kernel.annibocc_step(
            th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, self._kernel_consts,
            self.weights, self._features_t, net._out, self.u_prev, diag)
        if code:
            if code == 4:
                raise NonFiniteOutput(self.name, "measured_state", t)
            if code == 3:
                raise NonFiniteOutput(self.name, "u_d", t)
            axis = code - 1
            raise ConstraintBreach(axis, float(diag[axis]), float(self._ka[axis]), t)
        return ControlOutput(self.u_prev.copy(), PackedDiagnostics(DIAGNOSTICS, diag))

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step of (16), (26), (27); see the module docstring.

        The 2x2 algebra is closed-form scalar Python (cheaper than numpy calls on length-2
        arrays); only the RBF network and the weight update use numpy.

        Raises
        ------
        ConstraintBreach
            If ``|z1_i| >= k_a_i`` (checked before the barrier term divides).
        NonFiniteOutput
            If ``u_d`` is not finite; weights and memory are then left unchanged.
        """
        if self.backend == "numba":
            return self._compute_kernel(t, measured_state, reference)
        (a1, mL2, mgL, dp, dy, jy, m00, m01, kyp, kyy, c1p, c1y, c2p, c2y, kap, kay,
         ka2p, ka2y, lam, inv_kappa) = self._scalars()
        th, ps, thd, psd = state_floats(measured_state, self.name, t)
        ydp, ydy = pair_floats(reference.y_d)
        vdp, vdy = pair_floats(reference.yd_dot)
        adp, ady = pair_floats(reference.yd_ddot)
        z1p, z1y = th - ydp, ps - ydy
        if abs(z1p) >= kap:
            raise ConstraintBreach(0, z1p, kap, t)
        if abs(z1y) >= kay:
            raise ConstraintBreach(1, z1y, kay, t)
        alp, aly = vdp - c1p * z1p, vdy - c1y * z1y
        z2p, z2y = thd - alp, psd - aly
        aldp, aldy = adp - c1p * (thd - vdp), ady - c1y * (psd - vdy)

        u_prev = self.u_prev
        up0, up1 = u_prev.tolist()
        s = self.network.evaluate_values((th, ps, thd, psd, aldp, aldy, up0, up1))
        nnp, nny = (s @ self.weights).tolist()          # W^T S

        # F and M of eq. (7), closed form (see controllers.model.HeliModel).
        sn, cs = math.sin(th), math.cos(th)
        fp = (-mgL * cs - dp * thd - mL2 * psd**2 * sn * cs) / a1
        b1 = jy + mL2 * cs**2
        fy = (-dy * psd + 2.0 * mL2 * psd * thd * sn * cs) / b1
        m10, m11 = kyp / b1, kyy / b1
        rp = c2p * z2p + fp + z1p / (ka2p - z1p * z1p) + nnp
        ry = c2y * z2y + fy + z1y / (ka2y - z1y * z1y) + nny
        # (M M^T + lambda I)^-1 r, closed form for the symmetric 2x2 [[a, b], [b, d]].
        a = m00 * m00 + m01 * m01 + lam
        b = m00 * m10 + m01 * m11
        d = m10 * m10 + m11 * m11 + lam
        k = -inv_kappa / (a * d - b * b)
        vp, vy = k * (d * rp - b * ry), k * (a * ry - b * rp)
        u0, u1 = m00 * vp + m10 * vy, m01 * vp + m11 * vy   # M^T v
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise NonFiniteOutput(self.name, "u_d", t)

        # W(k+1) = W + dt Gamma (sign S z2^T - sigma W)  (forward Euler of (27)).
        w = self.weights
        gdt = self.dt * self._gamma
        if self._sigma:
            w *= 1.0 - gdt * self._sigma
        bvec = self._b
        bvec[0] = gdt * self._sign * z2p
        bvec[1] = gdt * self._sign * z2y
        np.multiply(self._s_col, bvec, out=self._wdot)
        w += self._wdot
        u_prev[0] = u0
        u_prev[1] = u1

        wf = w.ravel()
        w_norm = math.sqrt(float(wf @ wf))
        v_lyap = (-0.5 * (math.log1p(-(z1p * z1p) / ka2p) + math.log1p(-(z1y * z1y) / ka2y))
                  + 0.5 * (z2p * z2p + z2y * z2y))
        diag = np.array((z1p, z1y, z2p, z2y, alp, aly, aldp, aldy, vp, vy, nnp, nny,
                         z1p / kap, z1y / kay, w_norm, v_lyap,
                         0.5 * w_norm * w_norm / self._gamma))
        return ControlOutput(np.array((u0, u1)), PackedDiagnostics(DIAGNOSTICS, diag))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return {"name": self.name, "dt": self.dt, **self.gains.as_dict(),
                "rbf": self.network.describe(),
                "discretisation": "forward Euler of the adaptive law at dt",
                "V_diagnostic": "eq. (22) (barrier + 1/2 z2^T z2); V_w = 1/2 tr(W^T W)/Gamma"}

