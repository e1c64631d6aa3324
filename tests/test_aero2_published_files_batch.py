"""The published AERO files (unit F, unit D with its pitch spring) in BatchTwin, bit for bit
against single Twins: issue 19's "the batched engine runs the physical structure bit-equal",
on the files a judge loads (their beam tilt, air drag and one-sided spring included)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _support import step_batch_and_twins

from twin.plant.batch import BatchTwin
from twin.plant.params import load_params
from twin.plant.twin import Twin

FILES = Path(__file__).resolve().parent.parent / "docs" / "calibration"


@pytest.mark.parametrize("name", ["quanser-aero-unitF.toml", "quanser-aero2-unitD.toml",
                                  "quanser-aero2-unitD-weight.toml"])
def test_a_published_file_batched_equals_single_twins(name) -> None:
    p = load_params(FILES / name)
    assert p.physical
    rigs = [p, p.replace(Dp=1.3 * p.Dp)]
    batch = BatchTwin(rigs, nthread=2)
    single = [Twin(q) for q in rigs]
    rng = np.random.default_rng(19)
    u = rng.uniform(-24.0, 24.0, (6, 2, 2)).repeat(50, axis=0)   # held 0.1 s, both ways
    step_batch_and_twins(batch, single, u)
    assert not np.array_equal(batch.state[0], batch.state[1])     # the two rigs differ
