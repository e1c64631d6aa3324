"""ANNIBOCC, single and batched, pickles and deep-copies after a step: the copy steps on as
the original does, bit for bit. The single rig held its compiled overload (not picklable)
and views of the law's state (a pickled or deep-copied view is a copy of its own, so a copy
returned stale outputs); the batched law held views the numpy step writes through and its
threaded step's pool."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from controllers import BatchANNIBOCC, make_controller, make_reference
from controllers._annibocc_kernel import AVAILABLE
from twin.plant.params import PRESETS

PAPER = PRESETS["paper"]
BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not AVAILABLE, reason="numba (the fast extra) not installed"))]
COPIES = {"pickle": lambda c: pickle.loads(pickle.dumps(c)), "deepcopy": copy.deepcopy}


def _states(k: int, n: int | None = None) -> np.ndarray:
    """A few rigs' measured states at step ``k`` (a fixed, rig-varying wobble)."""
    rigs = 1 if n is None else n
    i = np.arange(rigs)[:, None]
    x = 0.02 * np.sin(0.3 * k + 0.1 * i + np.array([0.0, 1.0, 2.0, 3.0]))
    return x[0] if n is None else x


def _run(ctrl, start: int, steps: int, ref, dt: float, n: int | None = None) -> list:
    out = []
    for k in range(start, start + steps):
        o = ctrl.compute(k * dt, _states(k, n), ref(k * dt))
        out.append((np.array(o.u_d), o.diagnostics))
    return out


def _assert_same(a: list, b: list) -> None:
    for (ua, da), (ub, db) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ua, ub)
        assert list(da) == list(db)
        for key in da:
            np.testing.assert_array_equal(da[key], db[key], err_msg=key)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_stepped_annibocc_copies_and_steps_on_as_the_original(backend, how) -> None:
    ref, dt = make_reference("paper"), PAPER.control_period
    ctrl = make_controller("annibocc", PAPER.model(), dt, backend=backend)
    _run(ctrl, 0, 3, ref, dt)
    twin = COPIES[how](ctrl)
    from_copy = _run(twin, 3, 4, ref, dt)          # the copy first: it shares no state
    _assert_same(from_copy, _run(ctrl, 3, 4, ref, dt))
    twin.reset()
    ctrl.reset()
    _assert_same(_run(twin, 0, 2, ref, dt), _run(ctrl, 0, 2, ref, dt))


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_stepped_batch_annibocc_copies_and_steps_on_as_the_original(backend, how) -> None:
    """256 rigs on two threads: the compiled step has made its pool."""
    ref, dt, n = make_reference("paper"), PAPER.control_period, 256
    ctrl = BatchANNIBOCC(PAPER.model(), dt, n, backend=backend, nthread=2)
    try:
        _run(ctrl, 0, 2, ref, dt, n)
        twin = COPIES[how](ctrl)
        try:
            from_copy = _run(twin, 2, 3, ref, dt, n)
            _assert_same(from_copy, _run(ctrl, 2, 3, ref, dt, n))
        finally:
            twin.close()
    finally:
        ctrl.close()
