"""The compiled per-step kernels of the batched sweep against their numpy forms, bit for bit:
BatchTwin's period ends (:mod:`twin.plant._batch_kernel`), RunMetrics' step
(:mod:`twin.run._metrics_kernel`), the sweep loop's envelope test, clamp and errors
(:mod:`twin.sweep._kernel`), the batched law's shared reference rows and the ANNIBOCC
step's ``2**k``."""

from __future__ import annotations

import numpy as np
import pytest

from twin.plant.batch import BatchTwin, BatchUnstable
from twin.plant.params import PRESETS
from twin.run import _metrics_kernel
from twin.run.metrics import RunMetrics

pytest.importorskip("numba")

PAPER = PRESETS["paper"]


def _rigs(n: int) -> list:
    """``n`` paper rigs with their own masses, inertias and gear slack."""
    rng = np.random.default_rng(3)
    return [PAPER.replace(m=PAPER.m * f[0], Jp=PAPER.Jp * f[1], kappa=0.5 + 0.4 * f[2],
                          B1=0.1 + 0.2 * f[2], B2=-0.1 - 0.2 * f[2])
            for f in rng.uniform(0.8, 1.2, (n, 3))]


def _pair(control_period: float | None = None) -> tuple[BatchTwin, BatchTwin]:
    rigs = _rigs(12)
    fast = BatchTwin(rigs, nthread=2, control_period=control_period)
    slow = BatchTwin(rigs, nthread=2, control_period=control_period)
    slow._ends = None            # the numpy path
    assert fast._ends is not None
    return fast, slow


def _same(fast: BatchTwin, slow: BatchTwin) -> None:
    np.testing.assert_array_equal(fast._batch.state, slow._batch.state)
    np.testing.assert_array_equal(fast.tau, slow.tau)
    np.testing.assert_array_equal(fast.measured, slow.measured)
    np.testing.assert_array_equal(fast._warnings, slow._warnings)
    assert fast._latched == slow._latched


@pytest.mark.parametrize("control_period", [None, 0.002])
def test_compiled_period_ends_equal_the_numpy_path(control_period: float | None) -> None:
    """Saturating and reversing commands (the follower in and out of its clamp and slack),
    rigs blowing up and being reset, subsets: every float, report and latch the same."""
    fast, slow = _pair(control_period)
    rng = np.random.default_rng(0)
    x0 = rng.normal(0.0, 0.2, (12, 4))
    for bt in (fast, slow):
        bt.reset(x0)
    for k in range(120):
        u = rng.normal(0.0, 12.0, (12, 2)) * (1 if k % 20 < 10 else -1)
        ids = np.arange(0, 12, 2) if k % 17 == 5 else None
        if k in (30, 31, 70):          # rig 4 blows up (twice running), then rig 9
            for bt in (fast, slow):
                bt._batch.bind("qvel")[4 if k < 70 else 9, 0] = np.inf
        if k in (50, 90):
            for bt in (fast, slow):
                bt.reset(x0[[4, 9]], ids=np.array([4, 9]))
        out = []
        for bt in (fast, slow):
            try:
                out.append(("x", bt.step(u, ids=ids)))
            except BatchUnstable as exc:
                out.append(("unstable", (exc.rigs.tolist(), exc.reasons)))
        assert out[0][0] == out[1][0], k
        if out[0][0] == "x":
            np.testing.assert_array_equal(out[0][1], out[1][1])
        else:
            assert out[0][1] == out[1][1]
        _same(fast, slow)
    assert fast._latched == {} or fast._latched == slow._latched


def test_a_non_finite_command_is_refused_before_the_compiled_start() -> None:
    fast, slow = _pair()
    u = np.ones((12, 2))
    u[3, 1] = np.nan
    for bt in (fast, slow):
        before = bt._batch.state.copy()
        with pytest.raises(Exception, match="non-finite command"):
            bt.step(u)
        np.testing.assert_array_equal(bt._batch.state, before)


def _metrics_run(monkeypatch: pytest.MonkeyPatch, compiled: bool) -> RunMetrics:
    monkeypatch.setattr(_metrics_kernel, "AVAILABLE", compiled)
    rng = np.random.default_rng(1)
    n = 33
    m = RunMetrics(n, np.array([0.1, 0.2]))
    for k in range(60):
        err, u, tau = (rng.normal(0, s, (n, 2)) for s in (0.08, 8.0, 8.0))
        if k % 9 == 4:          # NaN errors and commands, unknown applied voltages
            err[2, 0] = np.nan
            u[7, 1] = np.nan
        if k % 13 == 6:
            tau[5, 1] = np.inf
        if k == 20:
            err[:, 1] = -0.0
            u[:, 0] = -0.0
        m.add(err, u, tau, u_sent=np.clip(u, -10.0, 10.0))
    return m


def test_compiled_metrics_step_equals_the_numpy_step(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = _metrics_kernel.add_step
    monkeypatch.setattr(_metrics_kernel, "add_step",
                        lambda *a: calls.append(real(*a)) or calls[-1])
    fast = _metrics_run(monkeypatch, True)
    assert calls.count(True) > 40 and False in calls     # both forms ran
    slow = _metrics_run(monkeypatch, False)
    for name, value in vars(slow).items():
        np.testing.assert_array_equal(vars(fast)[name], value, err_msg=name)
    assert np.isnan(fast._max_err).any() and np.isnan(fast._sumsq).any()


def test_the_sweep_loops_envelope_test_and_clamp_equal_numpy() -> None:
    from twin.sweep import _kernel

    rng = np.random.default_rng(2)
    n = 40
    lo, hi = np.full(n, -0.5), np.full(n, 0.6)
    vmax = rng.uniform(5.0, 24.0, (n, 2))
    seen = set()
    for case in range(60):
        x = rng.normal(0.0, 0.15, (n, 4))
        if case % 5 == 1:
            x[rng.integers(n), rng.integers(4)] = rng.choice([np.nan, np.inf, -np.inf])
        if case % 5 == 2:
            x[rng.integers(n), 0] = rng.choice([hi[0], lo[0], hi[0] + 1e-9])
        if case % 5 == 3:
            x[:, 2] = 1e308          # finite rows whose sum overflows: every rig inside
        expect = bool(np.isfinite(x).all() and (x[:, 0] >= lo).all() and (x[:, 0] <= hi).all())
        assert _kernel.inside(x, lo, hi) == expect, case
        seen.add(expect)
        u = rng.normal(0.0, 20.0, (n, 2))
        u[rng.integers(n), rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf, -0.0])
        out = np.empty((n, 2))
        _kernel.clamp(u, -vmax, vmax, out)
        np.testing.assert_array_equal(out, np.minimum(np.maximum(u, -vmax), vmax))
        assert np.array_equal(np.signbit(out), np.signbit(np.minimum(np.maximum(u, -vmax),
                                                                     vmax)))
    assert seen == {True, False}


def test_the_batched_laws_shared_reference_rows_are_numpys_copy() -> None:
    from controllers import _annibocc_kernel

    rng = np.random.default_rng(4)
    y_d, yd_dot, yd_ddot = (rng.normal(0.0, 1.0, 2) for _ in range(3))
    yd_ddot[1] = -0.0
    rows = np.full((3, 7, 2), np.nan)
    _annibocc_kernel.reference_rows(rows, y_d, yd_dot, yd_ddot)
    expect = np.empty((3, 7, 2))
    expect[0], expect[1], expect[2] = y_d, yd_dot, yd_ddot
    np.testing.assert_array_equal(rows, expect)
    assert np.array_equal(np.signbit(rows), np.signbit(expect))


def test_the_sweep_loops_errors_equal_numpy() -> None:
    from twin.sweep import _kernel

    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 0.3, (30, 4))
    x[3, 0], x[4, 1], x[5, 0] = np.nan, np.inf, 0.25
    y_d = np.array([0.25, -0.1])
    out = np.full((30, 2), np.nan)
    _kernel.errors(x, y_d, out)
    expect = x[:, :2] - y_d
    np.testing.assert_array_equal(out, expect)
    assert np.array_equal(np.signbit(out), np.signbit(expect))


def test_the_compiled_pow2_is_the_tables_float_for_every_k() -> None:
    """The ANNIBOCC step's ``2**k`` from the float's bits (its activations' loop vectorises)
    is the table's entry of :func:`controllers.rbf.pow2` for every exponent it can take."""
    import numba

    from controllers.rbf import POW2_NEG, pow2

    compiled = numba.njit(lambda k: pow2(k))
    ks = -np.arange(1023.0)
    got = np.array([compiled(k) for k in ks])
    assert got.tobytes() == POW2_NEG.tobytes()
    assert got.tobytes() == np.array([pow2(k) for k in ks]).tobytes()
