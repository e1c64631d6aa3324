"""ANNIBOCC, eqs. (16), (26), (27): adaptive-law sign, constraint, batch path, contracts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.annibocc import ANNIBOCC
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.base import Reference
from controllers.errors import ConstraintBreach, NonFiniteOutput
from controllers.references import PaperSinusoid
from twin.plant.params import PRESETS

MODEL = PRESETS["paper"].model()
DT = PRESETS["paper"].control_period


def _vdot_terms(law: str, seed: int, err: float = 0.05) -> tuple[float, float]:
    """V_dot of (28) along the closed-loop error system, and the value (29) predicts.

    The "plant" is frozen at one instant and its uncertainty is exactly the function (24)
    ``f = W*^T S(zeta)`` for random ideal weights W*: then ``z2_dot = F + kappa (M M^T +
    lambda I) v + W*^T S`` with the controller's own ``v``, and W_dot is read off the
    controller's own (Euler) weight update. ``err`` scales z1 and z2 (rad, rad/s): near
    the origin the sign-indefinite cross term, linear in z2, dominates the quadratic ones.
    """
    rng = np.random.default_rng(seed)
    w0 = rng.normal(size=(150, 2))
    # Wide scales keep every Gaussian active even for large errors (alpha_dot ~ c1^2 z1).
    scale = [0.5, 0.5, 10.0, 10.0, 1e3, 1e3, 1e2, 1e2]
    ctl = ANNIBOCC(MODEL, DT, sigma=0.0, adaptive_law=law, rbf_input="normalised",
                   rbf_scale=scale, initial_weights=w0)
    ref = Reference(rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.3, 0.3, 2),
                    rng.uniform(-0.3, 0.3, 2))
    # Rates near the reference's keep alpha_dot small, so S(zeta) is far from 0.
    z1 = rng.uniform(-err, err, 2)
    x = np.concatenate([ref.y_d + z1,
                        ref.yd_dot - 100.0 * z1 + rng.uniform(-err, err, 2)])
    out = ctl.compute(0.0, x, ref)
    dg = out.diagnostics
    z1, z2, v = dg["z1"], dg["z2"], dg["v"]
    zeta = np.concatenate([x[:2], x[2:], dg["alpha_dot"], np.zeros(2)])
    s = ctl.network.evaluate(zeta).copy()
    assert s.max() > 1e-3
    w_star = rng.normal(size=(150, 2))
    w_tilde = w0 - w_star
    w_dot = (ctl.weights - w0) / DT
    m = MODEL.M(x[:2])
    z1_dot = x[2:] - ref.yd_dot
    z2_dot = (MODEL.F(x[:2], x[2:]) + MODEL.kappa * (m @ m.T + 0.1 * np.eye(2)) @ v
              + w_star.T @ s)
    ka2 = ctl.gains.k_a**2
    vdot = (np.sum(z1 * z1_dot / (ka2 - z1**2)) + z2 @ z2_dot
            + np.trace(w_tilde.T @ w_dot) / ctl.gains.gamma)
    c1, c2 = ctl.gains.c1, ctl.gains.c2
    predicted = -np.sum(c1 * z1**2 / (ka2 - z1**2)) - z2 @ (c2 * z2)
    return float(vdot), float(predicted)


@pytest.mark.parametrize("err", [0.05, 1e-4])
@pytest.mark.parametrize("seed", range(5))
def test_consistent_law_cancels_weight_error_term(seed: int, err: float) -> None:
    vdot, predicted = _vdot_terms("consistent", seed, err)
    assert vdot == pytest.approx(predicted, rel=1e-6)
    assert vdot <= 0.0


def test_printed_law_does_not_cancel() -> None:
    results = [_vdot_terms("as_printed", seed, 1e-4) for seed in range(10)]
    assert any(abs(v - p) > 1e-3 * abs(p) for v, p in results)
    assert any(v > 0.0 for v, _ in results)


def test_constraint_breach_raised_before_division() -> None:
    ctl = ANNIBOCC(MODEL, DT)
    ref = Reference.constant([0.0, 0.0])
    for z in (0.1, -0.1, 0.2):
        with pytest.raises(ConstraintBreach) as info:
            ctl.compute(0.5, np.array([0.0, z, 0.0, 0.0]), ref)
        assert info.value.axis == 1 and info.value.k_a == pytest.approx(0.1)
    assert not ctl.weights.any() and not ctl.u_prev.any()   # nothing committed


def test_never_nan_near_bound() -> None:
    ctl = ANNIBOCC(MODEL, DT)
    ref = Reference.constant([0.0, 0.0])
    for z in 0.1 * (1.0 - np.logspace(-1, -14, 30)):
        out = ctl.compute(0.0, np.array([z, -z, 0.0, 0.0]), ref)
        assert np.all(np.isfinite(out.u_d))


def test_nan_state_raises_and_state_unchanged() -> None:
    ctl = ANNIBOCC(MODEL, DT, rbf_input="normalised")
    ref = PaperSinusoid()(0.0)
    ctl.compute(0.0, np.zeros(4), ref)
    w = ctl.weights.copy()
    with pytest.raises(NonFiniteOutput):
        ctl.compute(DT, np.array([0.0, 0.0, np.nan, 0.0]), ref)
    np.testing.assert_array_equal(ctl.weights, w)


def test_unknown_keyword_and_bad_values() -> None:
    with pytest.raises(TypeError):
        ANNIBOCC(MODEL, DT, gama=3.0)
    with pytest.raises(TypeError):
        BatchANNIBOCC(MODEL, DT, 2, c3=1.0)
    with pytest.raises(ValueError):
        ANNIBOCC(MODEL, DT, k_a=-0.1)
    with pytest.raises(ValueError):
        ANNIBOCC(MODEL, DT, adaptive_law="printed")
    with pytest.raises(ValueError):
        ANNIBOCC(MODEL, 0.0)


def test_defaults_are_paper_values_and_describe_is_json() -> None:
    ctl = ANNIBOCC(MODEL, DT)
    g = ctl.gains
    assert (g.gamma, g.sigma, g.lam, g.nodes, g.width) == (3.0, 0.01, 0.1, 150, 2.0)
    np.testing.assert_array_equal(g.c1, [100, 100])
    np.testing.assert_array_equal(g.c2, [150, 100])
    assert not ctl.weights.any() and ctl.weights.shape == (150, 2)
    d = json.loads(json.dumps(ctl.describe()))
    assert d["adaptive_law"] == "consistent" and d["k_a"] == [0.1, 0.1]


def test_control_law_by_hand() -> None:
    """u_d of (26) from the formula with a general matrix inverse."""
    rng = np.random.default_rng(3)
    w0 = rng.normal(size=(150, 2))
    ctl = ANNIBOCC(MODEL, DT, initial_weights=w0, rbf_input="normalised")
    ref = Reference(np.array([0.05, -0.1]), np.array([0.1, 0.2]), np.array([-0.05, 0.1]))
    x = np.array([0.06, -0.12, 0.3, -0.1])
    out = ctl.compute(0.0, x, ref)
    z1 = x[:2] - ref.y_d
    alpha = -100 * z1 + ref.yd_dot
    z2 = x[2:] - alpha
    alpha_dot = -100 * (x[2:] - ref.yd_dot) + ref.yd_ddot
    s = ctl.network.evaluate(np.concatenate([x[:2], x[2:], alpha_dot, [0, 0]]))
    m = MODEL.M(x[:2])
    rhs = np.array([150, 100]) * z2 + MODEL.F(x[:2], x[2:]) + z1 / (0.01 - z1**2) + w0.T @ s
    v = -np.linalg.solve(m @ m.T + 0.1 * np.eye(2), rhs) / MODEL.kappa
    np.testing.assert_allclose(out.u_d, m.T @ v, rtol=1e-12)
    np.testing.assert_allclose(out.diagnostics["nn_output"], w0.T @ s, rtol=1e-12)
    np.testing.assert_allclose(ctl.weights, w0 + DT * 3.0 * (np.outer(s, z2) - 0.01 * w0),
                               rtol=1e-12)


def test_batch_equals_single_rig() -> None:
    n_rigs, steps = 4, 60
    rng = np.random.default_rng(11)
    kw = {"rbf_input": "normalised", "k_a": 0.3}
    w0 = rng.normal(size=(150, 2))
    batch = BatchANNIBOCC(MODEL, DT, n_rigs, initial_weights=w0, **kw)
    singles = [ANNIBOCC(MODEL, DT, initial_weights=w0, **kw) for _ in range(n_rigs)]
    nn_max = 0.0
    ref_gen = PaperSinusoid()
    for k in range(steps):
        t = k * DT
        ref = ref_gen(t)
        states = np.concatenate([ref.y_d + rng.uniform(-0.05, 0.05, (n_rigs, 2)),
                                 ref.yd_dot + rng.uniform(-0.01, 0.01, (n_rigs, 2))], axis=1)
        out = batch.compute(t, states, ref)
        ub = out.u_d
        nn_max = max(nn_max, float(np.abs(out.diagnostics["nn_output"]).max()))
        for i, c in enumerate(singles):
            ui = c.compute(t, states[i], ref).u_d
            np.testing.assert_allclose(ub[i], ui, rtol=1e-12, atol=1e-12)
    for i, c in enumerate(singles):
        np.testing.assert_allclose(batch.weights[i], c.weights, rtol=1e-12, atol=1e-12)
    assert nn_max > 1e-2                                   # the network is active
    assert np.abs(batch.weights - w0).max() > 1e-6         # and adapted


def test_batch_breach_names_rig() -> None:
    batch = BatchANNIBOCC(MODEL, DT, 3)
    states = np.zeros((3, 4))
    states[2, 0] = 0.2
    with pytest.raises(ConstraintBreach) as info:
        batch.compute(0.0, states, Reference.constant([0.0, 0.0]))
    assert info.value.rig == 2 and info.value.axis == 0


def test_deterministic_and_reset() -> None:
    def run(ctl: ANNIBOCC) -> np.ndarray:
        ref_gen = PaperSinusoid()
        x = np.zeros(4)
        out = []
        for k in range(200):
            out.append(ctl.compute(k * DT, x, ref_gen(k * DT)).u_d)
            x = x + DT * np.array([x[2], x[3], 0.1, -0.1])
        return np.array(out)

    a = ANNIBOCC(MODEL, DT, rbf_input="normalised")
    first = run(a)
    a.reset()
    np.testing.assert_array_equal(run(a), first)
    np.testing.assert_array_equal(run(ANNIBOCC(MODEL, DT, rbf_input="normalised")), first)
    r1 = ANNIBOCC(MODEL, DT, rng=np.random.default_rng(5))
    r2 = ANNIBOCC(MODEL, DT, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(r1.network.centres, r2.network.centres)


#: Gains that differ per axis and from the defaults, so that a constant read under the
#: wrong name (pitch for yaw, c1 for c2, ...) by the compiled step changes the result.
DISTINCT_GAINS = {"c1": (40.0, 7.071), "c2": (12.0, 9.0), "k_a": (0.3, 0.2), "lam": 0.3,
                  "gamma": 2.5, "sigma": 0.05, "adaptive_law": "as_printed"}


@pytest.mark.parametrize("rbf_input, gains", [("raw", {}), ("normalised", {}),
                                              ("normalised", DISTINCT_GAINS)])
def test_numba_backend_equals_numpy_backend(rbf_input: str, gains: dict) -> None:
    """The fused numba step (optional 'fast' extra) is the numpy law to round-off."""
    from controllers import _annibocc_kernel

    if not _annibocc_kernel.AVAILABLE:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(5)
    w0 = rng.normal(size=(150, 2))
    a = ANNIBOCC(MODEL, DT, backend="numpy", rbf_input=rbf_input, initial_weights=w0, **gains)
    b = ANNIBOCC(MODEL, DT, backend="numba", rbf_input=rbf_input, initial_weights=w0, **gains)
    ref = PaperSinusoid()
    for k in range(500):
        r = ref(k * DT)
        x = np.concatenate([r.y_d + rng.uniform(-0.02, 0.02, 2), r.yd_dot + rng.normal(0, 0.1, 2)])
        oa, ob = a.compute(k * DT, x, r), b.compute(k * DT, x, r)
        np.testing.assert_allclose(ob.u_d, oa.u_d, rtol=1e-12, atol=1e-12)
        for key in oa.diagnostics:
            np.testing.assert_allclose(ob.diagnostics[key], oa.diagnostics[key], rtol=1e-12,
                                       atol=1e-12)
    np.testing.assert_allclose(b.weights, a.weights, rtol=1e-12, atol=1e-12)
    with pytest.raises(ConstraintBreach):
        b.compute(0.0, np.array([0.0, 0.2, 0.0, 0.0]), Reference.constant([0.0, 0.0]))


def test_numba_step_calls_its_compiled_overload_bit_for_bit_as_the_dispatcher() -> None:
    """The single rig binds the compiled step once (no per-call type resolution of its 16
    arguments) and gets from it what the dispatcher gives, bit for bit, int and list inputs
    included; its error codes still raise."""
    from controllers import _annibocc_kernel

    if not _annibocc_kernel.AVAILABLE:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(6)
    w0 = rng.normal(size=(150, 2))
    a = ANNIBOCC(MODEL, DT, backend="numba", initial_weights=w0, **DISTINCT_GAINS)
    b = ANNIBOCC(MODEL, DT, backend="numba", initial_weights=w0, **DISTINCT_GAINS)
    b._kernel_step = _annibocc_kernel.annibocc_step     # the dispatcher, per call
    ref = PaperSinusoid()
    for k in range(200):
        r = ref(k * DT)
        x = np.concatenate([r.y_d + rng.uniform(-0.02, 0.02, 2), rng.normal(0, 0.1, 2)])
        if k % 50 == 7:
            x = [0, 0, 0, 0] if k == 7 else x.tolist()   # ints; a list
        oa, ob = a.compute(k * DT, x, r), b.compute(k * DT, x, r)
        np.testing.assert_array_equal(oa.u_d, ob.u_d)
        np.testing.assert_array_equal(oa.diagnostics.packed, ob.diagnostics.packed)
        if k == 0:
            step = a._kernel_step
    assert a._kernel_step is step and step is not _annibocc_kernel.annibocc_step
    np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ConstraintBreach):
        a.compute(0.0, np.array([0.0, 0.2, 0.0, 0.0]), Reference.constant([0.0, 0.0]))
    with pytest.raises(NonFiniteOutput):
        a.compute(0.0, np.array([np.nan, 0.0, 0.0, 0.0]), ref(0.0))


def test_packed_diagnostics_reads_like_a_dict() -> None:
    out = ANNIBOCC(MODEL, DT, backend="numpy").compute(0.0, np.zeros(4), PaperSinusoid()(0.0))
    d = dict(out.diagnostics)
    assert set(d) == {"z1", "z2", "alpha", "alpha_dot", "v", "nn_output", "z1_over_ka",
                      "w_norm", "V", "V_w"}
    assert d["z1"].shape == (2,) and isinstance(d["w_norm"], float)


def test_single_rig_numpy_path_equals_the_batch_of_one() -> None:
    """The single rig's float path and the vector form: the same law, every diagnostic."""
    rng = np.random.default_rng(8)
    w0 = rng.normal(size=(150, 2))
    kw = {"rbf_input": "normalised", "initial_weights": w0, **DISTINCT_GAINS}
    single = ANNIBOCC(MODEL, DT, backend="numpy", **kw)
    batch = BatchANNIBOCC(MODEL, DT, 1, backend="numpy", **kw)
    ref = PaperSinusoid()
    for k in range(50):
        r = ref(k * DT)
        x = np.concatenate([r.y_d + rng.uniform(-0.02, 0.02, 2), rng.normal(0, 0.1, 2)])
        a, b = single.compute(k * DT, x, r), batch.compute(k * DT, x[None, :], r)
        np.testing.assert_allclose(a.u_d, b.u_d[0], rtol=1e-12, atol=1e-12)
        assert set(a.diagnostics) == set(b.diagnostics)
        for key, value in a.diagnostics.items():
            np.testing.assert_allclose(value, b.diagnostics[key][0], rtol=1e-12, atol=1e-12,
                                       err_msg=key)
    np.testing.assert_allclose(single.weights, batch.weights[0], rtol=1e-12, atol=1e-12)
    assert np.abs(single.weights - w0).max() > 1e-6           # the weights adapted


def test_kernel_constants_are_a_named_record() -> None:
    from controllers.annibocc_law import LawConstants, law_constants
    from controllers.model import ModelConstants

    ctl = ANNIBOCC(MODEL, DT, **DISTINCT_GAINS)
    k = law_constants(MODEL, ctl.gains, DT)
    assert LawConstants._fields[:len(ModelConstants._fields)] == ModelConstants._fields
    rec = k.record()
    assert rec.dtype.names == LawConstants._fields
    assert (rec[0]["c1y"], rec[0]["ka2p"], rec[0]["gain"]) == (7.071, 0.3 * 0.3,
                                                                -DT * 2.5)
    assert rec[0]["decay"] == 1.0 - DT * 2.5 * 0.05
