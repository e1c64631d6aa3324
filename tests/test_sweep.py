"""Monte Carlo sweeps: draws, the batched runs against the single-rig path, failures, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from twin.errors import SimulationUnstable
from twin.sweep import engine
from twin.sweep.engine import rerun, run_batch
from twin.sweep.runner import run_sweep
from twin.sweep.sampling import BACKLASH_FIELDS, SweepSpec, sample_run
from twin.sweep.store import SweepFolderError

pytest.importorskip("pyarrow")


def _table_rows(path) -> list[dict]:
    import pyarrow.parquet as pq

    rows = pq.read_table(path).to_pylist()
    for r in rows:
        r.pop("wall_s", None)
    return rows


def test_draws_stay_within_their_bounds_and_depend_on_seed_and_index_only() -> None:
    spec = SweepSpec(controller="pid", params="quanser-heli", perturb=0.2, backlash_spread=0.1,
                     initial_spread=0.05, noise=0.002, n=300, seed=4)
    nominal = spec.nominal()
    draws = [sample_run(spec, i, nominal) for i in range(spec.n)]
    plant = [k for k in draws[0].factors if k not in BACKLASH_FIELDS]
    assert {"Jp", "Jy", "Dp", "Dy", "Kpp", "Kpy", "Kyp", "Kyy", "L", "m"} <= set(plant)
    for d in draws:
        for name, f in d.factors.items():
            half = spec.backlash_spread if name in BACKLASH_FIELDS else spec.perturb
            assert 1 - half <= f <= 1 + half, name
            assert getattr(d.params, name) == pytest.approx(getattr(nominal, name) * f, rel=1e-15)
        assert np.all(np.abs(d.initial_state[:2]) <= spec.initial_spread)
        assert np.all(d.initial_state[2:] == 0.0)
        assert d.params.voltage_limits.tolist() == nominal.voltage_limits.tolist()
    # the spread is used: factors fill the interval, not a point
    f = np.array([d.factors["Jp"] for d in draws])
    assert f.min() < 0.83 and f.max() > 1.17
    # run 7's draw is the same in a sweep of another size and batching
    other = SweepSpec(**{**spec.to_dict(), "n": 8, "batch_size": 3})
    again = sample_run(other, 7)
    assert again.seed == draws[7].seed and again.factors == draws[7].factors
    assert len({d.seed for d in draws}) == spec.n
    with pytest.raises(ValueError):
        SweepSpec(controller="pid", perturb=1.5)
    with pytest.raises(ValueError):
        SweepSpec(controller="pid", noise=-1.0)


@pytest.mark.parametrize("controller", ["annibocc", "smc", "lqr", "pid"])
def test_batched_rows_equal_the_single_rig_path(controller: str) -> None:
    """Per-rig parameters, backlash spread, initial spread and noise: each row is what
    simulate's path (run_closed_loop on SafeRig(SimRig)) gives for that run."""
    params = "paper" if controller == "annibocc" else "quanser-heli"
    spec = SweepSpec(controller=controller, params=params, perturb=0.2, backlash_spread=0.2,
                     initial_spread=0.04, noise=0.0005, n=3, duration=0.4, seed=1)
    rows = run_batch(spec, range(3), nthread=2)
    for row in rows:
        _, s = rerun(spec, row["index"])
        assert row["stop_reason"] == s["stop_reason"]
        assert row["steps"] == s["steps"]
        assert row["constraint_breaches"] == s["constraint_breaches"]
        for key in ("max_abs_error_rad", "rms_error_rad", "input_total_variation",
                    "max_abs_u_d", "max_abs_tau"):
            for j, ax in enumerate(("pitch", "yaw")):
                assert row[f"{key}_{ax}"] == pytest.approx(s[key][j], rel=1e-9, abs=1e-12)


def test_breaching_rigs_stop_alone_as_in_simulate() -> None:
    spec = SweepSpec(controller="annibocc", params="paper", perturb=0.0, initial_spread=0.2,
                     n=6, duration=0.3, seed=2)
    rows = run_batch(spec, range(6), nthread=1)
    stops = [r["stop_reason"] for r in rows]
    assert any(s.startswith("constraint breach") for s in stops)
    assert "completed" in stops
    for row in rows:
        _, s = rerun(spec, row["index"])
        assert (row["stop_reason"], row["steps"], row["constraint_breaches"]) == \
            (s["stop_reason"], s["steps"], s["constraint_breaches"])


def test_a_run_that_raises_is_a_row_and_the_sweep_goes_on(monkeypatch, tmp_path) -> None:
    spec = SweepSpec(controller="lqr", params="paper", initial_spread=0.05, n=4,
                     duration=0.1, seed=3, batch_size=4)   # paper: no encoders, x(0) exact
    marker = sample_run(spec, 2).initial_state[1]
    real = engine.BATCH_LAWS["lqr"]

    class Faulty(real):
        def compute(self, t, x, ref):
            if t == 0.0 and np.any(x[:, 1] == marker):
                raise SimulationUnstable("injected fault")
            return super().compute(t, x, ref)

    monkeypatch.setitem(engine.BATCH_LAWS, "lqr", Faulty)
    out = run_sweep(spec, tmp_path / "s", plots=False)
    rows = _table_rows(out.table)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert rows[2]["error"] == "SimulationUnstable: injected fault"
    assert all(r["error"] is None and r["stop_reason"] == "completed"
               for i, r in enumerate(rows) if i != 2)
    assert out.aggregate["failed"] == 1
    assert json.loads((tmp_path / "s" / "summary.json").read_text())["runs"] == 4


def test_a_bug_in_a_run_propagates_rather_than_becoming_a_row(monkeypatch) -> None:
    """A TypeError is the project's bug, not a draw's outcome: no failed row, no silent
    rerun of the batch one run at a time (issue 22 item 5)."""
    spec = SweepSpec(controller="lqr", params="paper", initial_spread=0.05, n=2,
                     duration=0.05, seed=3, batch_size=2)
    real = engine.BATCH_LAWS["lqr"]
    calls = []

    class Buggy(real):
        def compute(self, t, x, ref):
            calls.append(t)
            raise TypeError("a bug")

    monkeypatch.setitem(engine.BATCH_LAWS, "lqr", Buggy)
    with pytest.raises(TypeError, match="a bug"):
        run_batch(spec, [0, 1], nthread=1)
    assert len(calls) == 1   # not rerun per run


def test_an_interrupted_sweep_resumes_with_the_same_table(monkeypatch, tmp_path) -> None:
    spec = SweepSpec(controller="pid", params="quanser-heli", perturb=0.2, n=5, duration=0.1,
                     seed=5, batch_size=2)
    full = run_sweep(spec, tmp_path / "full", plots=False)

    def interrupt(done, total, size):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "cut", plots=False, on_batch=interrupt)
    assert len(list((tmp_path / "cut" / "parts").glob("*.parquet"))) == 1
    calls = []
    real = engine.run_batch

    def counting(spec_, indices, **kw):
        calls.append(list(indices))
        return real(spec_, indices, **kw)

    monkeypatch.setattr("twin.sweep.backends.run_batch", counting)
    resumed = run_sweep(spec, tmp_path / "cut", plots=False)
    assert calls == [[2, 3], [4]]
    assert _table_rows(resumed.table) == _table_rows(full.table)
    with pytest.raises(SweepFolderError, match="seed"):
        run_sweep(SweepSpec(**{**spec.to_dict(), "seed": 6}), tmp_path / "cut")


@pytest.mark.network   # a local Ray talks over loopback sockets
def test_local_and_ray_give_the_same_table(tmp_path) -> None:
    pytest.importorskip("ray")
    spec = SweepSpec(controller="smc", params="quanser-heli", perturb=0.2, backlash_spread=0.1,
                     initial_spread=0.02, noise=0.001, n=4, duration=0.1, seed=8, batch_size=2)
    local = run_sweep(spec, tmp_path / "local", plots=False)
    ray_ = run_sweep(spec, tmp_path / "ray", backend="ray", num_cpus=2, plots=False)
    assert _table_rows(ray_.table) == _table_rows(local.table)
    assert ray_.aggregate["this_session"]["backend"] == "ray"


def _sweep_cli(out, *extra: str) -> list[str]:
    return ["sweep", "--controller", "pid", "--params", "quanser-heli", "--perturb", "0.2",
            "--n", "3", "--duration", "0.2", "--batch-size", "3", "--seed", "2", "--no-plots",
            "--quiet", "--record-worst", "2", "--out", str(out), *extra]


def test_worst_runs_are_re_run_alone_and_checked_against_their_rows(tmp_path, capsys) -> None:
    from twin.cli.main import main

    assert main(_sweep_cli(tmp_path / "s")) == 0
    agg = json.loads((tmp_path / "s" / "summary.json").read_text())
    checks = agg["worst_rerun_checks"]
    assert len(checks) == 2 and all(c["reproduced"] and not c["differences"] for c in checks)
    assert (tmp_path / "s" / checks[0]["recording"]).is_file()
    md = (tmp_path / "s" / "summary.md").read_text()
    assert "2 of 2 reproduce their rows" in md
    assert "Gains: kp = None; ki = None; kd = None; bandwidth = [5, 5];" in md


def test_a_worst_run_that_does_not_reproduce_its_row_fails_the_sweep(monkeypatch, tmp_path,
                                                                     capsys) -> None:
    from twin.cli.main import main
    from twin.sweep import runner

    real = runner.rerun

    def drifting(spec, index, *, rrd_path=None):
        rec, summary = real(spec, index, rrd_path=rrd_path)
        summary["rms_error_rad"] = [v * (1 + 1e-6) for v in summary["rms_error_rad"]]
        return rec, summary

    monkeypatch.setattr(runner, "rerun", drifting)
    assert main(_sweep_cli(tmp_path / "s")) == 1
    err = capsys.readouterr().err
    assert "heli2dof sweep: error: run" in err and "rms_error_rad_pitch" in err
    checks = json.loads((tmp_path / "s" / "summary.json").read_text())["worst_rerun_checks"]
    assert not any(c["reproduced"] for c in checks)


def test_missing_matplotlib_is_refused_before_any_run(monkeypatch, tmp_path, capsys) -> None:
    import sys

    from twin.cli.main import main

    monkeypatch.setitem(sys.modules, "matplotlib", None)   # import matplotlib -> ImportError
    args = [a for a in _sweep_cli(tmp_path / "s") if a != "--no-plots"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "heli2dof sweep: error: the plots need matplotlib" in err and "--no-plots" in err
    assert not (tmp_path / "s").exists()


def test_plots_cover_the_varied_parameters_and_rank_what_drives_the_error(tmp_path) -> None:
    pytest.importorskip("matplotlib")
    import pyarrow as pa

    from twin.sweep.report import parameter_columns, plot_errors, rank_correlation, variance_share

    rng = np.random.default_rng(0)
    f_jp = 1 + rng.uniform(-0.2, 0.2, 50)
    err = 0.01 * f_jp + 1e-4 * rng.standard_normal(50)        # driven by Jp only
    table = pa.table({"f_Jp": f_jp, "f_kappa": np.ones(50), "Jp": 0.0384 * f_jp,
                      "kappa": np.full(50, 0.8), "theta0": np.zeros(50),
                      "psi0": rng.uniform(-0.05, 0.05, 50),
                      "max_abs_error_rad_pitch": err,
                      "max_abs_error_rad_yaw": rng.uniform(0.0, 0.01, 50),
                      "constraint_breaches": np.zeros(50, dtype=np.int64),
                      "k_a_pitch": np.full(50, 0.1), "k_a_yaw": np.full(50, 0.1)})
    assert parameter_columns(table) == ["Jp", "psi0"]       # kappa and theta0 not varied
    assert rank_correlation(f_jp, err) > 0.9
    assert abs(rank_correlation(f_jp, rng.uniform(size=50))) < 0.5
    assert rank_correlation(np.ones(50), err) is None
    x = rng.uniform(-1.0, 1.0, 2000)
    two_sided = x**2 + 0.05 * rng.standard_normal(2000)      # no monotone trend
    assert abs(rank_correlation(x, two_sided)) < 0.1 and variance_share(x, two_sided) > 0.8
    assert variance_share(x, rng.standard_normal(2000)) < 0.02
    assert variance_share(np.ones(50), err) is None
    names = [p.name for p in plot_errors(table, tmp_path)]
    assert names == ["sensitivity.png", "error_vs_Jp.png", "error_vs_psi0.png"]
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)


def test_each_distinct_sweep_gets_its_own_default_folder_and_finds_it_again() -> None:
    import argparse

    from twin.cli import sweep

    parser = argparse.ArgumentParser()
    sweep.add_parser(parser.add_subparsers())

    def out(*extra: str):
        return sweep.default_out(parser.parse_args(["sweep", "--controller", "pid", *extra]))

    assert str(out()) == "sweeps/pid-paper-n1000-seed0"
    # -n, as the README's and the bench's rows spell it (it was refused: only --n existed)
    assert out("-n", "8") == out("--n", "8") and str(out("-n", "8")).endswith("-n8-seed0")
    assert out("--perturb", "0.2") == out()                    # a default, spelled out
    assert str(out("--gain-set", "paper-tuned")) == "sweeps/pid-paper-paper-tuned-n1000-seed0"
    others = {out("--perturb", "0.1"), out("--gain", "kp=1,1"), out("--duration", "5"),
              out("--noise", "0.001"), out("--batch-size", "64")}
    assert len(others) == 5 and out() not in others
    assert out("--perturb", "0.1") == out("--perturb", "0.1")  # resumes where it left off


@pytest.mark.parametrize("bad, said", [
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--n", "0"], "--n (runs) must be >= 1"),
    (["--batch-size", "0"], "--batch-size must be >= 1"),
    (["--perturb", "1.5"], "--perturb must be in [0, 1)"),
    (["--perturb", "nan"], "--perturb must be in [0, 1), got nan"),
    (["--noise", "-1"], "--noise must be a finite angle >= 0 rad"),
    (["--gain-set", "nope"], "--gain-set nope: pid has the gain sets default, paper-tuned"),
    (["--gain", "bandwith=3,3"], "pid has no gain 'bandwith'"),
    (["--backend", "ray", "--num-cpus", "0"], "--num-cpus must be >= 1"),
])
def test_careless_sweep_arguments_get_a_clear_error_and_no_folder(tmp_path, capsys, bad,
                                                                 said) -> None:
    from twin.cli.main import main

    out = tmp_path / "s"
    assert main(["sweep", "--controller", "pid", "--n", "2", "--duration", "0.1", "--quiet",
                 "--no-plots", "--out", str(out), *bad]) == 2
    err = capsys.readouterr().err
    assert err.startswith("heli2dof sweep: error: ") and said in err, err
    assert not out.exists()
