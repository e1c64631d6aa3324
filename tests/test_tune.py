"""Gain tuning with Optuna: a known optimum under a constraint, resume, and the real path."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from twin.sweep.sampling import SweepSpec
from twin.sweep.tune import Dim, TrialFigures, best_feasible, evaluate_gains, gains_of, tune

optuna = pytest.importorskip("optuna")
pytest.importorskip("pyarrow")

SPACE = (Dim("a", 0, 0.1, 10.0), Dim("a", 1, 0.1, 10.0))


def _synthetic(gains) -> TrialFigures:
    """Unconstrained optimum at a = (5, 0.5); a[0] <= 2 is the constraint, so the constrained
    optimum is a = (2, 0.5)."""
    a0, a1 = gains["a"]
    cost = (math.log(a0 / 5.0)) ** 2 + (math.log(a1 / 0.5)) ** 2
    return TrialFigures(objective=cost, bad_runs=int(a0 > 2.0), sat_excess=-1.0)


def test_tune_finds_the_constrained_optimum() -> None:
    study = tune(SPACE, _synthetic, n_trials=150, storage=None, study_name="s", seed=1)
    best = best_feasible(study)
    a0, a1 = best.user_attrs["gains"]["a"]
    assert a0 <= 2.0 and a0 == pytest.approx(2.0, rel=0.1) and a1 == pytest.approx(0.5, rel=0.15)
    # the unconstrained optimum was seen and rejected: the constraint decides
    assert min(t.value for t in study.trials) < best.value


def test_a_study_resumes_from_its_storage(tmp_path) -> None:
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = tune(SPACE, _synthetic, n_trials=4, storage=storage, study_name="s", seed=1,
                 baseline={"a": [1.0, 1.0]})
    assert study.trials[0].params == {"a[0]": 1.0, "a[1]": 1.0}   # the baseline goes first
    study = tune(SPACE, _synthetic, n_trials=3, storage=storage, study_name="s", seed=2,
                 baseline={"a": [1.0, 1.0]})
    assert len(study.trials) == 7                                   # resumed, not restarted
    assert sum(1 for t in study.trials if t.user_attrs.get("baseline")) == 1


def test_gains_of_builds_per_axis_and_scalar_gains() -> None:
    space = (Dim("c1", 0, 1, 10), Dim("c1", 1, 1, 10), Dim("lam", None, 0.01, 1))
    assert gains_of({"c1[0]": 2.0, "c1[1]": 3.0, "lam": 0.5}, space) == \
        {"c1": [2.0, 3.0], "lam": 0.5}


def test_tune_command_writes_a_gains_file_the_law_accepts(tmp_path, capsys) -> None:
    from controllers import make_controller
    from twin.cli.main import main
    from twin.plant.params import PRESETS

    out = tmp_path / "t"
    code = main(["tune", "--controller", "pid", "--params", "quanser-heli", "--n", "2",
                 "--duration", "0.3", "--trials", "2", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "current gains" in text and (out / "study.db").exists()
    gains = tomllib.loads((out / "best_gains.toml").read_text())
    p = PRESETS["quanser-heli"]
    ctl = make_controller("pid", p.model(), p.control_period, **gains)
    assert np.all(ctl.bandwidth > 0)
    assert main(["tune", "--controller", "pid", "--trials", "0", "--out", str(out)]) == 2
    assert "heli2dof tune: error: --trials" in capsys.readouterr().err
    # a short study's estimate is in seconds, not "about 0 min"
    assert main(["tune", "--controller", "pid", "--params", "quanser-heli", "--n", "2",
                 "--duration", "0.3", "--trials", "2", "--out", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    assert "the 2 trials take about " in text and " 0 min" not in text, text


def test_quanser_heli_gains_keep_every_constraint_on_the_nominal_rig() -> None:
    """The tuned ANNIBOCC set: no breach and commands within +-24 / +-15 V (the tune goal)."""
    from controllers.annibocc import QUANSER_HELI_GAINS
    from controllers.base import json_ready

    spec = SweepSpec(controller="annibocc", params="quanser-heli", perturb=0.0, n=1,
                     duration=5.0, gains=json_ready(dict(QUANSER_HELI_GAINS)))
    fig = evaluate_gains(spec, {})
    assert fig.bad_runs == 0 and fig.sat_excess <= 0.0, fig
    assert fig.objective < 2.0


def test_an_infeasible_trial_names_only_the_constraints_it_broke() -> None:
    from twin.cli.sweep import _why
    from twin.sweep.tune import TrialFigures

    assert _why(TrialFigures(1.0, 16, -0.01)) == "16 of the runs breached or stopped early"
    assert _why(TrialFigures(1.0, 0, 0.02)) == (
        "clamped on 3.0 % of a run's steps (at most 1 % allowed)")
    both = _why(TrialFigures(1.0, 2, 0.5))
    assert both.startswith("2 of the runs") and "51.0 %" in both


@pytest.mark.parametrize("controller", ["pid", "lqr"])
def test_paper_tuned_sets_hold_the_constraint_on_drawn_rigs_where_the_defaults_do_not(
        controller: str) -> None:
    """The rounded ``paper-tuned`` sets that tune found keep every constraint on a few of the
    ±20 % rigs it was tuned on (the first 2 draws, 10 s), where the defaults breach."""
    from controllers.base import json_ready
    from controllers.registry import controller_entry

    _, tuned = controller_entry(controller).gain_set("paper-tuned", "paper")
    spec = SweepSpec(controller=controller, params="paper", perturb=0.2, n=2, duration=10.0,
                     seed=0, gains=json_ready(tuned))
    fig = evaluate_gains(spec, {})
    assert fig.bad_runs == 0 and fig.sat_excess <= 0.0, fig
    assert fig.objective < 1.5
    default = evaluate_gains(SweepSpec(**{**spec.to_dict(), "gains": {}}), {})
    assert default.bad_runs > 0


def test_a_new_study_is_quiet_no_optuna_info_line(caplog) -> None:
    # `heli2dof tune` printed "[I ...] A new study created in memory/RDB with name: ..." among
    # its own lines: Optuna's INFO logging is quietened before the study is created
    optuna.logging.set_verbosity(optuna.logging.INFO)
    optuna.logging.enable_propagation()
    try:
        with caplog.at_level("INFO", logger="optuna"):
            tune(SPACE, _synthetic, n_trials=1, storage=None, study_name="quiet", seed=1)
    finally:
        optuna.logging.disable_propagation()
    assert not [r for r in caplog.records if r.name.startswith("optuna")
                and r.levelno < 30], [r.getMessage() for r in caplog.records]
