"""Barrier term of eqs. (15), (20)-(26) and the RBF network of eqs. (13)-(14)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.blf import blf_potential, blf_term, blf_term_derivative, check_constraint
from controllers.errors import ConstraintBreach
from controllers.rbf import (
    EXP_CUTOFF,
    EXP_CUTOFF_VALUE,
    RBFNetwork,
    activation,
    exp_split,
    hypercube_centres,
)

KA = np.array([0.1, 0.2])


def test_blf_term_closed_form_and_gradient_of_potential() -> None:
    z = np.array([0.03, -0.15])
    np.testing.assert_allclose(blf_term(z, KA), z / (KA**2 - z**2), rtol=1e-15)
    # The term is the gradient of the potential (20).
    h = 1e-7
    for i in range(2):
        dz = np.zeros(2)
        dz[i] = h
        fd = (blf_potential(z + dz, KA) - blf_potential(z - dz, KA)) / (2 * h)
        assert fd == pytest.approx(blf_term(z, KA)[i], rel=1e-6)


def test_blf_derivative_matches_fd_and_is_bounded_below() -> None:
    zs = np.linspace(-0.0999, 0.0999, 201)
    h = 1e-8
    for z in zs:
        zz = np.array([z, z])
        fd = (blf_term(zz + h, KA) - blf_term(zz - h, KA)) / (2 * h)
        d = blf_term_derivative(zz, KA)
        np.testing.assert_allclose(d, fd, rtol=1e-4)
        assert np.all(d >= 1.0 / KA**2 * (1 - 1e-12))


def test_lemma2_inequality() -> None:
    for z in np.linspace(-0.0999, 0.0999, 101):
        zz = np.array([z, 0.0])
        pot = 2.0 * blf_potential(zz, KA)        # log(k^2/(k^2 - z^2))
        assert pot <= z * z / (KA[0] ** 2 - z * z) + 1e-15


@pytest.mark.parametrize("z1", [0.1, -0.1, 0.1000001, 5.0])
def test_breach_at_and_beyond_bound(z1: float) -> None:
    with pytest.raises(ConstraintBreach) as info:
        blf_term(np.array([z1, 0.0]), KA)
    assert info.value.axis == 0 and info.value.k_a == 0.1 and info.value.z1 == z1
    with pytest.raises(ConstraintBreach):
        check_constraint(np.array([0.0, -0.2]), KA)


def test_finite_just_inside_bound() -> None:
    z = np.nextafter(0.1, 0.0)
    val = blf_term(np.array([z, 0.0]), KA)
    assert np.all(np.isfinite(val)) and val[0] > 1e10


def test_centres_deterministic_distinct_and_paper_shaped() -> None:
    c = hypercube_centres()
    assert c.shape == (150, 8) and set(np.unique(c)) == {-1.0, 1.0}
    assert len({tuple(r) for r in c}) == 150
    np.testing.assert_array_equal(c, hypercube_centres())
    # every coordinate is covered by both signs in nearly equal numbers
    assert np.all(np.abs(c.sum(axis=0)) <= 10)
    r1 = hypercube_centres(rng=np.random.default_rng(7))
    r2 = hypercube_centres(rng=np.random.default_rng(7))
    np.testing.assert_array_equal(r1, r2)
    assert len({tuple(r) for r in r1}) == 150
    with pytest.raises(ValueError):
        hypercube_centres(257)


def test_rbf_matches_naive_formula_with_scale() -> None:
    rng = np.random.default_rng(0)
    c = hypercube_centres()
    scale = np.array([0.5, 0.5, 1, 1, 1, 1, 80.0, 80.0])
    net = RBFNetwork(c, 2.0, scale)
    for _ in range(20):
        z = rng.normal(size=8) * scale
        naive = np.exp(-np.sum((z / scale - c) ** 2, axis=1) / 4.0)
        np.testing.assert_allclose(net.evaluate(z), naive, rtol=1e-12, atol=1e-300)
    # at a centre the node is exactly 1
    assert net.evaluate(c[3] * scale)[3] == 1.0


def test_rbf_batch_equals_single() -> None:
    rng = np.random.default_rng(1)
    net = RBFNetwork(hypercube_centres(), 2.0)
    z = rng.normal(size=(9, 8))
    batch = net.evaluate_batch(z)
    assert batch.shape == (9, 150)
    for k in range(9):
        np.testing.assert_allclose(batch[k], net.evaluate(z[k]), rtol=1e-12, atol=1e-300)


def test_rbf_raw_paper_inputs_are_inert() -> None:
    net = RBFNetwork(hypercube_centres(), 2.0)
    zeta = np.array([0.1, 0.2, 0.1, 0.3, 0.0, 0.0, 100.0, -80.0])   # u_d of order 10^2 V
    assert net.evaluate(zeta).max() < 1e-100


def _exp_points() -> np.ndarray:
    rng = np.random.default_rng(3)
    return np.concatenate([rng.uniform(EXP_CUTOFF, 0.0, 200_000), -rng.uniform(0, 1, 20_000),
                           -np.logspace(-20, 0, 20_000), [0.0, -0.0, EXP_CUTOFF]])


def test_exp_split_is_within_one_ulp_of_exp() -> None:
    """rbf's exp (the compiled step's) against extended precision, on [EXP_CUTOFF, 0]."""
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("numpy.longdouble is not extended precision here")
    x = _exp_points()
    y, k = exp_split(x)
    got = np.ldexp(y, k.astype(np.int64))
    exact = np.exp(x.astype(np.longdouble))
    ulps = np.abs((got.astype(np.longdouble) - exact) / np.spacing(exact.astype(float)))
    assert float(ulps.max()) < 1.0
    assert np.mean(got == exact.astype(float)) > 0.85   # correctly rounded


def test_activation_is_the_underflow_rule_with_exp_split() -> None:
    """On floats and compiled alike (the compiled loop vectorises: the same floats)."""
    from controllers import _annibocc_kernel

    x = np.concatenate([_exp_points()[::50], [-700.5, -746.0, -1e4, 0.25, -np.inf]])
    py = np.array([activation(float(v)) for v in x])
    y, k = exp_split(np.clip(x, EXP_CUTOFF, 0.0))
    rule = np.where(x > EXP_CUTOFF, np.ldexp(y, k.astype(np.int64)) - EXP_CUTOFF_VALUE, 0.0)
    np.testing.assert_array_equal(py, rule)
    assert py.max() <= 1.0 and py.min() == 0.0
    if _annibocc_kernel.AVAILABLE:
        np.testing.assert_array_equal([_annibocc_kernel._activation(v) for v in x], py)
