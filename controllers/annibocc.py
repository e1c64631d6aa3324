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
(``make_controller("annibocc", model, dt, **QUANSER_HELI_GAINS)``, the gain set
``quanser-heli``, which ``heli2dof simulate --params quanser-heli`` uses by default) is a set
tuned on the twin for that rig; how, and its figures, are in the constant's comment in
:mod:`controllers.annibocc_law` (``heli2dof tune`` searches such sets).

Diagnostics
-----------
``z1, z2, alpha, alpha_dot, v, nn_output`` (``W^T S``), ``z1_over_ka`` (2 each),
``w_norm`` (Frobenius norm of W), ``V`` = the computable Lyapunov function (22)
``1/2 sum log(k_a^2/(k_a^2-z1^2)) + 1/2 z2^T z2`` (without any weight term), and
``V_w`` = ``1/2 tr(W^T Gamma^-1 W)`` (the weight term of (28) with ``W*`` unknown, set to 0).

Code
----
The step is written once, as functions of :mod:`controllers.annibocc_law` (tracking errors,
breach check, eq. (26), the weight update of eq. (27), the diagnostics in their layout's
order; ``F`` and ``M`` of :func:`controllers.model.eq7`) and of :mod:`controllers.rbf` (the
exponents, one vector-matrix product per rig, and the one underflow rule of the
activations). :class:`ANNIBOCC` runs them on Python floats for one rig (its state is one rig
of a :class:`controllers.BatchANNIBOCC`), the batched law on (N,) columns, so that every rig
of a batch is this law bit for bit; where numba is installed both run the compiled step of
:mod:`controllers._annibocc_kernel`, which jits these very functions (one rig and N rigs,
bit for bit alike; against numpy to round-off: libm's ``exp`` and an ordered sum).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from controllers import _annibocc_kernel
from controllers.annibocc_batch import BatchANNIBOCC, kernel_error
from controllers.annibocc_law import (
    DEFAULT_K_A,
    DIAGNOSTICS,
    GAIN_SETS,
    QUANSER_HELI_GAINS,
    ANNIBOCCGains,
    Backend,
    breach_error,
    breached,
    control_input,
    default_gain_set,
    default_rbf_scale,
    diagnostics,
    lyapunov,
    network_output,
    tracking_errors,
    updated_weights,
    weight_norm2,
)
from controllers.base import (
    ControlOutput,
    PackedDiagnostics,
    Reference,
    reference_floats,
    state_floats,
)
from controllers.errors import NonFiniteOutput
from controllers.model import HeliModel, eq7
from controllers.rbf import activations

__all__ = ["ANNIBOCC", "ANNIBOCCGains", "DEFAULT_K_A", "GAIN_SETS", "QUANSER_HELI_GAINS",
           "default_gain_set", "default_rbf_scale"]

log = logging.getLogger(__name__)

_F64 = np.dtype(np.float64)


class ANNIBOCC:
    """Adaptive NN backstepping controller of Zhao et al. (2023), one rig.

    Parameters
    ----------
    model
        Nominal model (F, M, kappa of eqs. 7, 1): the controller's belief about the plant
        (fixed at construction).
    dt
        Control period, s.
    rng
        Optional generator for random RBF centres; ``None`` = deterministic centres.
    initial_weights
        W(0), shape (nodes, 2); ``None`` = zeros (paper).
    backend
        ``"numpy"`` (the equations of :mod:`controllers.annibocc_law` on Python floats, numpy
        for the network and the weights), ``"numba"`` (the compiled step of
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
        if initial_weights is not None:
            initial_weights = np.asarray(initial_weights, dtype=float)
            if initial_weights.ndim != 2:
                raise ValueError(f"initial_weights must have shape (nodes, 2), got "
                                 f"{initial_weights.shape}")
        # One rig of the vector form holds the gains, the network and the state (W, u_prev).
        self._law = BatchANNIBOCC(model, dt, 1, rng=rng, initial_weights=initial_weights,
                                  backend=self.backend, **gains)
        self.model = model
        self.dt = self._law.dt
        self.gains = self._law.gains
        self.network = self._law.network
        self._bind_views()

    def _bind_views(self) -> None:
        """The views of the law's state this rig reads and the compiled step writes, and no
        compiled step yet (at construction, and after a copy or an unpickling: a pickled
        view is a copy of its own, and the compiled overload is not picklable)."""
        law = self._law
        #: u_d of the previous step, V, shape (2,) (a view of the state)
        self.u_prev = law.u_prev[0]
        self._kernel_args = (law._record, law._wt[0], law._feat_t, law._s[0],
                             law.u_prev[0])
        #: the compiled step for exactly the types of these arguments (bound on first use)
        self._kernel_step: Any = None

    def __getstate__(self) -> dict[str, Any]:
        """The law without its views and compiled step (:meth:`_bind_views` makes them
        again): ``pickle`` and ``copy.deepcopy`` work after a step."""
        state = self.__dict__.copy()
        for name in ("u_prev", "_kernel_args", "_kernel_step"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    @property
    def weights(self) -> np.ndarray:
        """W, shape (nodes, 2): a view of the state (writing to it changes the weights)."""
        return self._law.weights[0]

    def reset(self) -> None:
        """W back to W(0); the previous input in zeta back to 0."""
        self._law.reset()

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step of (16), (26), (27); see the module docstring.

        Raises
        ------
        ConstraintBreach
            If ``|z1_i| >= k_a_i`` (checked before the barrier term divides).
        NonFiniteOutput
            If the measured state or ``u_d`` is not finite; weights and memory are then left
            unchanged.
        """
        if self.backend == "numba":
            return self._compute_kernel(t, measured_state, reference)
        law, k = self._law, self._law.constants
        th, ps, thd, psd = state_floats(measured_state, self.name, t)
        ydp, ydy, vdp, vdy, adp, ady = reference_floats(reference)
        z1p, alp, z2p, aldp = tracking_errors(k.c1p, th, thd, ydp, vdp, adp)
        z1y, aly, z2y, aldy = tracking_errors(k.c1y, ps, psd, ydy, vdy, ady)
        bp, by = breached(k, z1p, z1y)
        if bp or by:
            raise breach_error(k, z1p, z1y, t)
        up0, up1 = self.u_prev.tolist()
        zeta = (th, ps, thd, psd, aldp, aldy, up0, up1)
        law._feat[0, :16] = zeta + tuple([z * z for z in zeta])
        self.network.exponents(law._feat3, law._s3)
        s = activations(law._s)
        nnp, nny = network_output(law._wt, s)[0].tolist()
        f0, f1, m00, m01, m10, m11 = eq7(k, math.sin(th), math.cos(th), thd, psd)
        vp, vy, u0, u1 = control_input(k, z1p, z1y, z2p, z2y, f0, f1, m00, m01, m10, m11,
                                       nnp, nny)
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise NonFiniteOutput(self.name, "u_d", t)
        b = np.array(((k.gain * z2p,), (k.gain * z2y,)))
        law._wt = updated_weights(k.decay, law._wt, law._s3, b)   # a new store, as the batch's
        w_norm = math.sqrt(weight_norm2(law._wt)[0])
        self.u_prev[0] = u0
        self.u_prev[1] = u1
        diag = np.array(diagnostics(k, z1p, z1y, z2p, z2y, alp, aly, aldp, aldy, vp, vy, nnp,
                                    nny, w_norm, lyapunov(k, z1p, z1y, z2p, z2y)))
        return ControlOutput(np.array((u0, u1)), PackedDiagnostics(DIAGNOSTICS, diag))

    def _compute_kernel(self, t: float, measured_state: np.ndarray,
                        reference: Reference) -> ControlOutput:
        """:meth:`compute` through the compiled step (same law, same contracts)."""
        x = measured_state
        if type(x) is np.ndarray and x.shape == (4,) and x.dtype is _F64:
            th, ps, thd, psd = x.tolist()   # the kernel checks finiteness (code 4)
        else:
            th, ps, thd, psd = state_floats(x, self.name, t)
        ydp, ydy, vdp, vdy, adp, ady = reference_floats(reference)
        diag = np.empty(DIAGNOSTICS.size)
        step = self._kernel_step or self._bind_kernel()
        # the compiled overload itself: ten numbers (unboxed as float64, as numba unboxes any
        # number), the law's own arrays and a new float64 diag: the types it was bound to
        code = step(th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, *self._kernel_args, diag)
        if code:
            raise kernel_error(self.name, self._law.constants, code, t, th - ydp, ps - ydy,
                               name_rig=False)
        return ControlOutput(self.u_prev.copy(), PackedDiagnostics(DIAGNOSTICS, diag))

    def _bind_kernel(self) -> Any:
        """The compiled step for the kernel's argument types (ten floats, the law's arrays,
        a float64 diag), without the dispatcher's per-call type resolution."""
        self._kernel_step = _annibocc_kernel.entry_point(
            _annibocc_kernel.annibocc_step, *(0.0,) * 10, *self._kernel_args,
            np.empty(DIAGNOSTICS.size))
        return self._kernel_step

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return {"name": self.name, "dt": self.dt, **self.gains.as_dict(),
                "rbf": self.network.describe(),
                "discretisation": "forward Euler of the adaptive law at dt",
                "V_diagnostic": "eq. (22) (barrier + 1/2 z2^T z2); V_w = 1/2 tr(W^T W)/Gamma"}
