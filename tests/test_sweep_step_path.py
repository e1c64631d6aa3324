"""The sweep's per-step path without per-rig reductions in the common case: the envelope's
test, the batch's failure check and its state give what the per-rig forms give."""

from __future__ import annotations

import numpy as np
import pytest

from twin.hal.safety import Envelope
from twin.plant.batch import BatchTwin, BatchUnstable
from twin.plant.params import PRESETS
from twin.plant.twin import Twin
from twin.sweep.engine import _stop_outside

PAPER = PRESETS["paper"]


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_the_envelope_stops_exactly_the_rigs_a_per_rig_test_stops() -> None:
    rng = np.random.default_rng(4)
    n = 50
    envelopes = [Envelope.for_params(PAPER)] * n
    lo = np.full(n, envelopes[0].pitch[0])
    hi = np.full(n, envelopes[0].pitch[1])
    for case in range(40):
        x = rng.normal(0.0, 0.1, (n, 4))
        active = rng.random(n) > 0.2
        ids = np.flatnonzero(active)
        if case % 4 == 1:
            x[rng.integers(n), rng.integers(4)] = rng.choice([np.nan, np.inf, -np.inf])
        if case % 4 == 2:
            x[rng.choice(ids), 0] = hi[0] + 0.01
        if case % 4 == 3:
            x[:, 2] = 1e308        # finite rows whose sum overflows: the per-rig test decides
        expect = active & np.isfinite(x).all(axis=1) & (x[:, 0] >= lo) & (x[:, 0] <= hi)
        stop = ["completed"] * n
        _stop_outside(x, lo, hi, envelopes, stop, active)
        np.testing.assert_array_equal(active, expect)
        stopped = [i for i in ids if not expect[i]]
        assert [i for i, s in enumerate(stop) if s != "completed"] == stopped
        assert all(stop[i].startswith("EnvelopeBreach: ") for i in stopped)
        if case % 4 == 2:
            assert stopped


def test_state_is_the_stacked_columns() -> None:
    with BatchTwin(PAPER, 5, nthread=0) as bt:
        bt.reset(np.arange(20.0).reshape(5, 4) / 100)
        bt.step(np.ones((5, 2)))
        x = bt.state
        np.testing.assert_array_equal(x, np.stack(bt._x_cols, axis=1))
        assert x.flags.c_contiguous and x.shape == (5, 4)
        x[:] = 0.0                                   # a new array: the rigs keep theirs
        assert bt.state.any()


@pytest.mark.parametrize("field", ["qpos", "qvel"])
def test_a_rig_gone_non_finite_in_positions_or_velocities_is_named(field) -> None:
    """The common case checks the velocities only (as Twin.step); non-finite positions are
    MuJoCo's warning at the next step's start: either way that rig alone is named."""
    with BatchTwin(PAPER, 3, nthread=0) as bt:
        bt.reset()
        bt._batch.bind(field)[2, 0] = np.nan
        tw = Twin(PAPER)
        with pytest.raises(BatchUnstable) as info:
            bt.step(np.full((3, 2), 4.0))
        assert info.value.rigs.tolist() == [2]
        tw.step([4.0, 4.0])
        for i in (0, 1):
            np.testing.assert_array_equal(bt.state[i], tw.state)
