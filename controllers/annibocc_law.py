"""The ANNIBOCC law written once: its gains, its constants and the equations of one step.

Zhao et al. (2023), eqs. (16), (22), (26), (27); the derivation, the corrected sign of (27)
and the choices the paper leaves open are in :mod:`controllers.annibocc`.

The equations, the breach check, the weight update of eq. (27) and the diagnostics are
plain arithmetic on per-axis values, so that one source serves every path: Python floats
(the single-rig :class:`controllers.ANNIBOCC`), numpy arrays with one entry per rig
(:class:`controllers.BatchANNIBOCC`) and the compiled step of
:mod:`controllers._annibocc_kernel`, which jits these very functions. They call no other
function (numba jits each alone). ``F`` and ``M`` of eq. (7) come from
:func:`controllers.model.eq7`; the RBF exponents and the underflow rule of the activations
from :mod:`controllers.rbf`.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from controllers.base import DiagnosticsLayout
from controllers.errors import ConstraintBreach
from controllers.gains import Gains, gain
from controllers.model import HeliModel, ModelConstants
from controllers.rbf import (
    PAPER_INPUT_DIM,
    PAPER_NODES,
    PAPER_WIDTH,
    RBFNetwork,
    hypercube_centres,
)

__all__ = ["ANNIBOCCGains", "DEFAULT_K_A", "GAIN_SETS", "QUANSER_HELI_GAINS", "DIAGNOSTICS",
           "LawConstants", "law_constants", "tracking_errors", "breached", "breach_error",
           "control_input", "updated_weights", "network_output", "weight_norm2", "lyapunov",
           "diagnostics", "default_rbf_scale", "default_gain_set"]

DEFAULT_K_A = (0.1, 0.1)
"""Default output-error bound k_a, rad (see :mod:`controllers.annibocc` for the choice)."""

# Found on the twin by a grid + log-space coordinate-descent search (hard: no
# breach, no early stop, max |error| <= 1.5 deg on the nominal rig and on +-20 % perturbed
# plants of seeds 100-102; minimised: input TV + saturation time). On ``quanser-heli``, paper
# reference, 10 s, k_a = 0.1 rad (pitch / yaw):
#   max |error| 0.73 / 0.99 deg, RMS 0.21 / 0.62 deg, TV 94 / 262 V, 0 breaches, 0 % saturated
#   (paper gains: 0.27 / 0.26 deg, TV 14341 / 13803 V, 33 / 5 % saturated;
#    LQR+I: 0.38 / 1.09 deg, TV 309 / 448 V).
# 25 s: 0.73 / 0.99 deg, TV 201 / 638 V. +-20 % plants, seeds 0-4 (not seen by the search):
# 0 breaches, max |error| <= 1.24 deg pitch, <= 1.84 deg yaw (seed 4; others <= 1.19 deg).
# ``heli2dof tune --controller annibocc --params quanser-heli`` searches such sets (Optuna)
# and writes the best as a file for ``heli2dof simulate --gains``.
QUANSER_HELI_GAINS: dict[str, Any] = {"c1": (40.0, 7.071), "c2": (10.0, 10.0), "lam": 0.3}
"""ANNIBOCC gains for ``quanser-heli`` (+-24 V / +-15 V); other gains stay at the paper's."""

GAIN_SETS: dict[str, dict[str, Any]] = {"paper": {}, "quanser-heli": QUANSER_HELI_GAINS}
"""Named ANNIBOCC gain sets (``paper`` = the defaults of section 4.1); CLI choices."""


def default_gain_set(params_name: str) -> str:
    """The gain set for a parameter set's name: its own tuned set if any, else ``paper``."""
    return params_name if params_name in GAIN_SETS else "paper"


#: Diagnostics of one ANNIBOCC step, in packing order (0 = scalar); :func:`diagnostics`
#: gives their values in this order, for every path.
DIAGNOSTICS = DiagnosticsLayout([
    ("z1", 2), ("z2", 2), ("alpha", 2), ("alpha_dot", 2), ("v", 2), ("nn_output", 2),
    ("z1_over_ka", 2), ("w_norm", 0), ("V", 0), ("V_w", 0)])

Backend = Literal["auto", "numpy", "numba"]


def default_rbf_scale(model: HeliModel) -> np.ndarray:
    """Default per-component scale of ``zeta`` for ``rbf_input="normalised"``.

    Returns ``[0.5, 0.5, 1, 1, 1, 1, u_s, u_s]`` in (rad, rad, rad/s, rad/s, rad/s^2, rad/s^2,
    V, V), ``u_s = |m g L / Kpp| / kappa`` from the nominal ``model``.
    """
    u_s = abs(model.gravity_voltage(0.0)) / model.kappa
    return np.array([0.5, 0.5, 1.0, 1.0, 1.0, 1.0, u_s, u_s])


@dataclass(frozen=True, eq=False)
class ANNIBOCCGains(Gains):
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
        ``"consistent"`` (default, derived in :mod:`controllers.annibocc`) or
        ``"as_printed"``.
    rbf_input
        ``"raw"`` (as printed) or ``"normalised"``.
    rbf_scale
        Scale of ``zeta`` (8,) used when ``rbf_input="normalised"``; ``None`` = the model-derived
        default of :func:`default_rbf_scale`.
    """

    k_a: Any = gain(DEFAULT_K_A, "pair", unit="rad", doc="output-error bound",
                    positive=True)
    c1: Any = gain((100.0, 100.0), "pair", unit="1/s", doc="gain c1 of (16)", positive=True)
    c2: Any = gain((150.0, 100.0), "pair", unit="1/s", doc="gain c2 of (26)", positive=True)
    gamma: float = gain(3.0, "float", doc="adaptation gain Gamma of (27)", positive=True)
    sigma: float = gain(0.01, "float", doc="leakage sigma of (27)", nonnegative=True)
    lam: float = gain(0.1, "float", unit="(rad/s^2/V)^2", doc="regulariser lambda of (26)",
                      positive=True)
    nodes: int = gain(PAPER_NODES, "int", doc="number of RBF nodes", positive=True)
    width: float = gain(PAPER_WIDTH, "float", doc="Gaussian width b", positive=True)
    adaptive_law: str = gain("consistent", "choice", choices=("consistent", "as_printed"),
                             doc="sign of (27)")
    rbf_input: str = gain("raw", "choice", choices=("raw", "normalised"),
                          doc="network input zeta as printed or normalised")
    rbf_scale: Any = gain(None, "vector", n=PAPER_INPUT_DIM, optional=True, positive=True,
                          doc="scale of zeta (8) for normalised input; none = derived")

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


#: The gain and discretisation constants of one step, after the model's (see LawConstants).
_LAW_FIELDS = ("c1p", "c1y", "c2p", "c2y", "kap", "kay", "ka2p", "ka2y", "lam", "inv_kappa",
               "decay", "gain", "gamma")


class LawConstants(namedtuple("_LawConstants", ModelConstants._fields + _LAW_FIELDS)):
    """Every constant of one ANNIBOCC step, by name (model, gains, discretisation); floats.

    First the fields of :class:`controllers.model.ModelConstants` (the same names, read by
    :func:`controllers.model.eq7`); then, per axis (``p`` pitch, ``y`` yaw), ``c1``, ``c2``
    (1/s), ``ka`` (rad) and ``ka2 = ka^2``; ``lam`` and ``inv_kappa = 1/kappa`` of (26); and
    the forward-Euler weight update ``W <- W * decay + S (gain z2)^T`` of (27) with
    ``decay = 1 - dt Gamma sigma``, ``gain = dt Gamma sign`` (``sign = +1`` for the consistent
    law, ``-1`` as printed) and ``gamma`` (for ``V_w``). The compiled step receives it as a
    numpy record of the same field names (:meth:`record`).
    """

    __slots__ = ()

    def record(self) -> np.ndarray:
        """The constants as a numpy structured array of one record (for numba)."""
        dtype = np.dtype([(name, np.float64) for name in self._fields])
        return np.array([tuple(self)], dtype=dtype)


def law_constants(model: HeliModel, gains: ANNIBOCCGains, dt: float) -> LawConstants:
    """The :class:`LawConstants` of ``gains`` on the nominal ``model`` at period ``dt`` (s)."""
    gdt = dt * float(gains.gamma)
    sign = 1.0 if gains.adaptive_law == "consistent" else -1.0
    sigma = float(gains.sigma)
    (c1p, c1y), (c2p, c2y), (kap, kay) = (map(float, v) for v in (gains.c1, gains.c2,
                                                                  gains.k_a))
    return LawConstants(*model.constants, c1p=c1p, c1y=c1y, c2p=c2p, c2y=c2y, kap=kap,
                        kay=kay, ka2p=kap * kap, ka2y=kay * kay, lam=float(gains.lam),
                        inv_kappa=1.0 / model.kappa,
                        decay=1.0 - gdt * sigma if sigma else 1.0, gain=gdt * sign,
                        gamma=float(gains.gamma))


def tracking_errors(c1: Any, x1: Any, x2: Any, y_d: Any, yd_dot: Any, yd_ddot: Any
                    ) -> tuple[Any, Any, Any, Any]:
    """Eq. (16) on one axis, or on arrays: ``(z1, alpha, z2, alpha_dot)``.

    ``z1 = x1 - y_d``, ``alpha = -c1 z1 + yd_dot``, ``z2 = x2 - alpha`` and the exact
    ``alpha_dot = -c1 (x2 - yd_dot) + yd_ddot`` (rad, rad/s, rad/s, rad/s^2).
    """
    z1 = x1 - y_d
    alpha = yd_dot - c1 * z1
    z2 = x2 - alpha
    alpha_dot = yd_ddot - c1 * (x2 - yd_dot)
    return z1, alpha, z2, alpha_dot


def breached(k: Any, z1p: Any, z1y: Any) -> tuple[Any, Any]:
    """The output constraint: ``(|z1_p| >= k_a_p, |z1_y| >= k_a_y)`` (bools, or per rig)."""
    return abs(z1p) >= k.kap, abs(z1y) >= k.kay


def breach_error(k: Any, z1p: Any, z1y: Any, t: float, *, name_rig: bool = False
                 ) -> ConstraintBreach:
    """The :class:`ConstraintBreach` of the first breached rig (lowest index), pitch before
    yaw, from the tracking errors (floats, or one entry per rig); ``name_rig`` puts the rig's
    index in the error. Every path raises it (the compiled one after its return code)."""
    bp, by = (np.atleast_1d(v) for v in breached(k, z1p, z1y))
    rig = int(np.flatnonzero(bp | by)[0])
    axis = 0 if bp[rig] else 1
    z1 = float(np.atleast_1d((z1p, z1y)[axis])[rig])
    return ConstraintBreach(axis, z1, (k.kap, k.kay)[axis], t,
                            rig=rig if name_rig else None)


def control_input(k: Any, z1p: Any, z1y: Any, z2p: Any, z2y: Any, f0: Any, f1: Any,
                  m00: Any, m01: Any, m10: Any, m11: Any, nnp: Any, nny: Any
                  ) -> tuple[Any, Any, Any, Any]:
    """Eq. (26): ``(v_pitch, v_yaw, u_pitch, u_yaw)``, the intermediate ``v`` and ``u_d``.

    ``v = -(1/kappa) (M M^T + lambda I)^-1 r`` with
    ``r = c2 z2 + F + [z1_i / (k_a_i^2 - z1_i^2)] + W^T S`` and ``u_d = M^T v``; the
    symmetric 2x2 ``M M^T + lambda I = [[a, b], [b, d]]`` is inverted in closed form.
    ``k`` is a :class:`LawConstants` (or its record); ``nnp, nny`` are ``W^T S``.
    """
    rp = k.c2p * z2p + f0 + z1p / (k.ka2p - z1p * z1p) + nnp
    ry = k.c2y * z2y + f1 + z1y / (k.ka2y - z1y * z1y) + nny
    a = m00 * m00 + m01 * m01 + k.lam
    b = m00 * m10 + m01 * m11
    d = m10 * m10 + m11 * m11 + k.lam
    q = -k.inv_kappa / (a * d - b * b)
    vp = q * (d * rp - b * ry)
    vy = q * (a * ry - b * rp)
    return vp, vy, m00 * vp + m10 * vy, m01 * vp + m11 * vy


def updated_weights(decay: float, w: Any, s: Any, b: Any, out: Any = None) -> Any:
    """Forward Euler of the adaptive law (27): ``W(k+1) = W decay + S b^T`` elementwise, with
    ``decay = 1 - dt Gamma sigma`` and ``b = gain z2`` per axis (``gain = dt Gamma sign``,
    both of :class:`LawConstants`); floats, or arrays that broadcast (weights (N, 2, n), S as
    (N, 1, n), b as (N, 2, 1)). ``out`` (arrays only): W(k+1) written there, the same floats,
    instead of a new array (it may be ``w``: the batch's weights in place, without three new
    (N, 2, n) arrays a step)."""
    if out is None:
        return w * decay + s * b
    sb = s * b
    np.multiply(w, decay, out=out)
    return np.add(out, sb, out=out)


def network_output(wt: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``W^T S`` per rig: weights (N, 2, n) and S (N, n) -> (N, 2); one dot product per rig
    and axis (the same floats whatever N)."""
    return np.vecdot(wt, s[:, None, :])


def weight_norm2(wt: np.ndarray) -> np.ndarray:
    """The squared Frobenius norm of each rig's weights (N, 2, n) -> (N,) (the caller takes
    the square root: ``math.sqrt`` and ``np.sqrt`` round alike)."""
    flat = wt.reshape(wt.shape[0], -1)
    return np.vecdot(flat, flat)


def diagnostics(k: Any, z1p: Any, z1y: Any, z2p: Any, z2y: Any, alp: Any, aly: Any,
                aldp: Any, aldy: Any, vp: Any, vy: Any, nnp: Any, nny: Any, w_norm: Any,
                v: Any) -> tuple[Any, ...]:
    """The values of :data:`DIAGNOSTICS`, in its order (floats, or one entry per rig):
    the errors and signals of the step, ``z1 / k_a``, ``w_norm`` of the updated weights,
    ``v`` = ``V`` of :func:`lyapunov` (passed in: these functions call no other, so that
    numba jits each alone) and ``V_w = 1/2 ||W||^2 / Gamma``."""
    return (z1p, z1y, z2p, z2y, alp, aly, aldp, aldy, vp, vy, nnp, nny, z1p / k.kap,
            z1y / k.kay, w_norm, v, 0.5 * w_norm * w_norm / k.gamma)


def lyapunov(k: Any, z1p: Any, z1y: Any, z2p: Any, z2y: Any) -> Any:
    """The computable part of (22): ``1/2 sum log(k_a^2/(k_a^2-z1^2)) + 1/2 z2^T z2``."""
    return (-0.5 * (np.log1p(-(z1p * z1p) / k.ka2p) + np.log1p(-(z1y * z1y) / k.ka2y))
            + 0.5 * (z2p * z2p + z2y * z2y))
