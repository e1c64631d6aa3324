"""Batched plant (twin.batch) against single Twin runs, and the batch controller contract."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import BatchANNIBOCC, make_controller, make_reference
from controllers.errors import ConstraintBreach
from twin.batch import BatchTwin, run_batch_closed_loop
from twin.params import PRESETS
from twin.twin import Twin

PAPER = PRESETS["paper"]
X0 = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, -0.02, 0.0, 0.0], [0.0, 0.03, 0.1, -0.05]])


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
def test_open_loop_batch_equals_single_twins(preset: str) -> None:
    """Random commands (gear slack hitting both walls, saturation on quanser-heli)."""
    rng = np.random.default_rng(3)
    n = len(X0)
    u = rng.normal(0.0, 40.0, size=(400, n, 2))
    with BatchTwin(preset, n, nthread=0) as bt:
        bt.reset(X0)
        singles = [Twin(preset) for _ in range(n)]
        for tw, x in zip(singles, X0, strict=False):
            tw.reset(*x)
        for k in range(len(u)):
            xb = bt.step(u[k])
            for i, tw in enumerate(singles):
                np.testing.assert_allclose(xb[i], tw.step(u[k, i]), rtol=0, atol=1e-9)
                np.testing.assert_allclose(bt.tau[i], tw.tau, rtol=0, atol=1e-9)


def test_closed_loop_batch_equals_single_annibocc_runs() -> None:
    n = len(X0)
    ref = make_reference("paper")
    with BatchTwin(PAPER, n, nthread=2) as bt:
        bt.reset(X0)
        ctl = BatchANNIBOCC(PAPER.model(), PAPER.control_period, n, rbf_input="normalised")
        res = run_batch_closed_loop(ctl, bt, ref, 1.0)
    for i in range(n):
        tw = Twin(PAPER)
        tw.reset(*X0[i])
        single = make_controller("annibocc", PAPER.model(), PAPER.control_period,
                                 rbf_input="normalised")
        for k in range(len(res.t)):
            x = tw.state
            np.testing.assert_allclose(res.state[k, i], x, rtol=0, atol=1e-9)
            out = single.compute(k * PAPER.control_period, x, ref(k * PAPER.control_period))
            np.testing.assert_allclose(res.u_d[k, i], out.u_d, rtol=1e-9, atol=1e-9)
            tw.step(out.u_d)


def test_batch_rejects_bad_commands_and_names_breaching_rig() -> None:
    with BatchTwin(PAPER, 2, nthread=0) as bt:
        before = bt.state
        with pytest.raises(ValueError):
            bt.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
        with pytest.raises(ValueError):
            bt.step(np.zeros((3, 2)))
        np.testing.assert_array_equal(bt.state, before)
        bt.reset(np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0]]))
        ctl = BatchANNIBOCC(PAPER.model(), PAPER.control_period, 2)
        with pytest.raises(ConstraintBreach) as info:
            run_batch_closed_loop(ctl, bt, make_reference("paper"), 0.01)
        assert info.value.rig == 1 and info.value.axis == 1
