"""tools/tune_annibocc.py runs, and QUANSER_HELI_GAINS tracks on quanser-heli within its limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _support import load_tool

from controllers.annibocc import QUANSER_HELI_GAINS, ANNIBOCCGains
from twin.plant.params import PRESETS

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tune():
    return load_tool("tune_annibocc")


@pytest.fixture(scope="module")
def runs(tune):
    return {"paper": tune.evaluate(tune.PAPER_GAINS, duration=10.0),
            "tuned": tune.evaluate(QUANSER_HELI_GAINS, duration=10.0)}


def test_quick_search_runs_and_prints_table(tune, capsys) -> None:
    assert tune.main(["--quick", "--quiet", "--write"]) == 0
    out = capsys.readouterr().out
    for label in ("ANNIBOCC, paper gains", "ANNIBOCC, tuned", "LQR+I", "TV [V]",
                  "time saturated", "'c1': ("):
        assert label in out


def test_search_is_deterministic(tune) -> None:
    a = tune.Search(preset="quanser-heli", duration=0.5, max_error_deg=1.5, verbose=False)
    b = tune.Search(preset="quanser-heli", duration=0.5, max_error_deg=1.5, verbose=False)
    ga = a.grid((5.0, 20.0), (5.0,), (0.1,))
    gb = b.grid((5.0, 20.0), (5.0,), (0.1,))
    assert ga.gains == gb.gains and ga.cost == gb.cost


def test_gain_set_is_valid() -> None:
    g = ANNIBOCCGains(**QUANSER_HELI_GAINS)
    assert np.all(g.c1 > 0) and np.all(g.c2 > 0) and g.lam > 0


def test_quanser_gains_track_without_banging_the_limits(runs) -> None:
    tuned, paper = runs["tuned"], runs["paper"]
    assert not tuned.stopped_early and tuned.breaches == 0 and tuned.feasible
    # claimed 0.73 / 0.99 deg (controllers/annibocc.py); 0.2 deg margin
    assert np.all(tuned.max_err_deg <= [0.93, 1.2]), tuned.max_err_deg
    assert np.all(tuned.sat <= 0.01), tuned.sat
    assert np.all(paper.tv >= 5.0 * tuned.tv), (paper.tv, tuned.tv)
    # the paper's gains do bang: the contrast the tuned set exists for
    assert paper.sat[0] >= 0.1


@pytest.mark.slow
def test_quanser_gains_under_plant_perturbation(tune) -> None:
    for seed in range(5):
        plant = PRESETS["quanser-heli"].perturbed(np.random.default_rng(seed), 0.2)
        ev = tune.evaluate(QUANSER_HELI_GAINS, duration=10.0, plant=plant)
        assert not ev.stopped_early and ev.breaches == 0, seed
        # claimed <= 1.24 / 1.84 deg (seed 4 yaw); margin 0.25 deg
        assert np.all(ev.max_err_deg <= 2.1), (seed, ev.max_err_deg)
        assert np.all(ev.sat <= 0.01), (seed, ev.sat)
