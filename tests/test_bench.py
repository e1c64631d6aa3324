"""tools/bench.py's statistics: the paired ratio, its interval, the goal's status and the
A B A design of section (a) (fast: synthetic costs, no timing)."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from _support import load_tool

bench = load_tool("bench")


def machine_speed(n: int, seed: int = 1) -> np.ndarray:
    """A shared machine's slowdown per round: mostly 1-1.6x, a few rounds much slower."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(1.0, 1.6, n)
    f[rng.choice(n, n // 10, replace=False)] *= 3.0
    return f


def test_shared_noise_cancels_in_the_paired_ratio_not_in_the_ratio_of_minima():
    # cost 5 against 1, each pair sharing its round's speed: the paired estimate is 5 and
    # its two halves agree; a ratio of minima taken at different moments is not
    n = 60
    rng = np.random.default_rng(2)
    f = machine_speed(n)
    den = 1.0 * f * rng.uniform(1.0, 1.02, n)
    num = 5.0 * f * rng.uniform(1.0, 1.02, n)
    r = bench.pair_ratio(num, den)
    assert r.value == pytest.approx(5.0, rel=0.01)
    assert abs(r.halves[0] - r.halves[1]) / 5.0 < 0.01
    assert r.lo <= r.value <= r.hi and r.spread < 1.0
    # the minima are taken at different moments: their ratio is off by the speed's range
    den_shift = den.copy()
    den_shift[np.argmin(den)] /= 1.5      # one lucky baseline sample the case never met
    assert bench.ratio_of_mins(num, den_shift) > 5.0 * 1.4
    assert bench.pair_ratio(num, den_shift).value == pytest.approx(5.0, rel=0.01)


def test_trimmed_log_mean_ignores_a_few_interrupted_pairs_and_is_geometric():
    x = np.full(20, 2.0)
    x[[3, 11]] = 40.0                      # two pairs hit by an interrupt
    assert float(bench.trimmed_log_mean(x)) == pytest.approx(2.0)
    # a ratio and its inverse are estimated alike
    y = np.random.default_rng(3).lognormal(0.0, 0.3, 41) * 3.0
    assert float(bench.trimmed_log_mean(y)) * float(bench.trimmed_log_mean(1 / y)) \
        == pytest.approx(1.0)
    # along an axis, as the bootstrap uses it
    m = np.vstack([np.full(8, 2.0), np.full(8, 4.0)])
    assert np.allclose(bench.trimmed_log_mean(m, axis=1), [2.0, 4.0])


def test_the_interval_widens_with_the_pairs_noise_and_is_reproducible():
    rng = np.random.default_rng(4)
    den = np.ones(60)
    tight = bench.pair_ratio(2.0 * rng.lognormal(0, 0.01, 60), den)
    loose = bench.pair_ratio(2.0 * rng.lognormal(0, 0.2, 60), den)
    assert tight.spread < 1.0 < loose.spread < 20.0
    assert loose.lo < 2.0 < loose.hi
    again = bench.pair_ratio(2.0 * np.random.default_rng(4).lognormal(0, 0.01, 60), den)
    assert (again.lo, again.hi) == (tight.lo, tight.hi)


def test_one_pair_has_no_spread_and_scaled_keeps_the_interval():
    r = bench.pair_ratio([3.0], [1.5])
    assert (r.value, r.lo, r.hi, r.n) == (2.0, 2.0, 2.0, 1) and math.isnan(r.spread)
    s = bench.Ratio(2.0, 1.5, 2.5, (1.8, 2.2), 10).scaled(0.5)
    assert (s.value, s.lo, s.hi, s.halves) == (1.0, 0.75, 1.25, (0.9, 1.1))
    assert s.spread == pytest.approx(25.0)


@pytest.mark.parametrize("num, den", [([1.0, 2.0], [1.0]), ([], []), ([1.0, 0.0], [1.0, 1.0]),
                                      ([1.0, math.nan], [1.0, 1.0]), ([1.0], [-1.0])])
def test_pair_ratio_refuses_unpaired_or_non_positive_costs(num, den):
    with pytest.raises(ValueError, match="pair_ratio"):
        bench.pair_ratio(num, den)


@pytest.mark.parametrize("lo, hi, at_most, status", [
    (4.0, 4.8, True, "met"), (5.1, 6.0, True, "**not met**"), (4.7, 5.3, True, "not decidable"),
    (0.52, 0.6, False, "met"), (0.40, 0.48, False, "**not met**"),
    (0.45, 0.55, False, "not decidable")])
def test_goal_status_is_met_not_met_or_not_decidable(lo, hi, at_most, status):
    goal = 5.0 if at_most else 0.5
    r = bench.Ratio(0.5 * (lo + hi), lo, hi, (lo, hi), 40)
    assert bench.goal_status(r, goal, at_most=at_most) == status


def test_goal_status_of_one_pair_is_its_value():
    assert bench.goal_status(bench.Ratio(4.9, 4.9, 4.9, (4.9, 4.9), 1), 5.0) == "met"
    assert bench.goal_status(bench.Ratio(0.4, 0.4, 0.4, (0.4, 0.4), 1), 0.5,
                             at_most=False) == "**not met**"


def test_paired_rounds_puts_every_case_between_two_baseline_samples():
    calls: list[str] = []

    def case(name: str, cost: float):
        def f() -> np.ndarray:
            calls.append(name)
            return np.full(4, cost * bench.WINDOW)
        return f

    cases = {"bare": case("bare", 1.0), "a": case("a", 3.0), "b": case("b", 6.0)}
    s = bench.paired_rounds(cases, "bare", rounds=5)
    assert len(calls) == 5 * 5
    for r in range(5):
        seq = calls[5 * r: 5 * r + 5]
        assert seq[0::2] == ["bare"] * 3 and sorted(seq[1::2]) == ["a", "b"]
    assert len(s.samples["bare"]) == 15 and len(s.before["a"]) == len(s.after["a"]) == 5
    assert s.vs_base("a").value == pytest.approx(3.0)
    assert s.vs("b", "a").value == pytest.approx(2.0)
    assert s.typical("b") == pytest.approx(6.0) and s.min_ratio("b", "a") == pytest.approx(2.0)


def test_the_baseline_of_a_pair_is_the_mean_of_the_samples_around_it():
    # a machine slowing down linearly: the A B A mean cancels it in every ratio
    t = iter(range(1, 1000))

    def sample(cost: float):
        return lambda: np.full(2, cost * (1.0 + 0.1 * next(t)) * bench.WINDOW)

    s = bench.paired_rounds({"bare": sample(1.0), "x": sample(4.0)}, "bare", rounds=10)
    assert np.allclose(s.cost("x") / s.base_cost("x"), 4.0)


def test_adjacent_cases_follow_each_other_in_an_order_alternating_per_round():
    calls: list[str] = []

    def case(name: str, cost: float):
        def f() -> np.ndarray:
            calls.append(name)
            return np.full(2, cost * bench.WINDOW)
        return f

    cases = {k: case(k, c) for k, c in (("bare", 1.0), ("x", 2.0), ("safe", 5.5), ("loop", 5.0),
                                         ("y", 3.0))}
    s = bench.paired_rounds(cases, "bare", rounds=6, adjacent=[("safe", "loop")])
    per_round = 1 + 2 * 4
    for r in range(6):
        seq = [k for k in calls[per_round * r: per_round * (r + 1)] if k != "bare"]
        i = seq.index("safe")
        assert seq[i + 1: i + 2] == ["loop"] if r % 2 == 0 else seq[i - 1] == "loop"
    assert s.vs("safe", "loop", direct=True).value == pytest.approx(1.1)
    assert s.vs("safe", "loop").value == pytest.approx(1.1)


@pytest.mark.parametrize("rounds, chunks, sizes", [(60, 5, [12] * 5), (10, 4, [2, 3, 2, 3]),
                                                   (2, 5, [1, 1]), (1, 1, [1])])
def test_chunk_sizes_split_the_rounds_without_empty_parts(rounds, chunks, sizes):
    assert bench.chunk_sizes(rounds, chunks) == sizes


def test_logging_pairs_put_every_run_with_the_recorder_between_two_without():
    lg = {"on:proc": [2.2, 2.6], "off:proc": [1.0, 1.2, 1.4]}
    on, off = bench.logging_pairs(lg, "proc")
    assert np.allclose(on, [2.2, 2.6]) and np.allclose(off, [1.1, 1.3])
    assert bench.pair_ratio(on, off).value == pytest.approx(2.0, rel=1e-3)


def test_minima_ratio_finds_each_window_s_quiet_moment_and_has_an_interval():
    # 30 rounds of 10 windows: cost 5 against 1 when quiet, 1-3x slower at random moments
    rng = np.random.default_rng(5)
    slow_a = 1.0 + 2.0 * (rng.random((30, 10)) < 0.8) * rng.random((30, 10))
    slow_b = 1.0 + 2.0 * (rng.random((30, 20)) < 0.8) * rng.random((30, 20))
    r = bench.minima_ratio(5.0 * slow_a, 1.0 * slow_b)
    assert r.value == pytest.approx(5.0, rel=0.02)
    assert r.lo <= r.value <= r.hi and r.n == 30
    assert all(h == pytest.approx(5.0, rel=0.1) for h in r.halves)
    with pytest.raises(ValueError, match="minima_ratio"):
        bench.minima_ratio(np.ones((3, 4)), np.ones((2, 4)))


def test_round_minima_of_the_baseline_takes_each_round_s_samples_together():
    def const(c: float):
        return lambda: np.full(3, c)

    s = bench.paired_rounds({"bare": const(1.0), "x": const(4.0), "y": const(2.0)}, "bare",
                            rounds=4)
    assert s.round_minima("bare").shape == (4, 3) and s.round_minima("x").shape == (4, 3)
    r = s.vs_base_minima("x")
    assert r.value == pytest.approx(s.min_ratio("x")) == pytest.approx(4.0)


def test_bare_equivalents_cancel_a_machine_slowing_linearly_through_a_calibration():
    # a calibration of 4 spans of known work (bare steps) while the machine's per-step cost
    # moves linearly within each span (3 us, up to 4.5 us and back): each span's CPU is its
    # work at the mean speed over it
    work = np.array([2e6, 5e6, 1e6, 4e6])
    costs = np.array([3.0, 4.5, 4.5, 4.0, 3.0]) * 1e-6
    spans = work * 0.5 * (costs[:-1] + costs[1:])
    assert bench.bare_equivalents(costs, spans) == pytest.approx(work.sum())
    # the same CPU over one probe before and one after (the old figure) misses the slow
    # stretch: 30 % too much work
    old = spans.sum() / math.sqrt(costs[0] * costs[-1])
    assert old / work.sum() > 1.3
    # at a constant speed: the CPU over the cost; a span of 0 adds nothing
    assert bench.bare_equivalents([2e-6, 2e-6, 2e-6], [1.0, 0.0]) == pytest.approx(5e5)


@pytest.mark.parametrize("costs, spans", [([1.0, 1.0], []), ([1.0], [1.0]),
                                          ([1.0, 1.0, 1.0], [1.0]), ([1.0, 0.0], [1.0]),
                                          ([1.0, 1.0], [-1.0]), ([1.0, math.inf], [1.0])])
def test_bare_equivalents_refuse_unmatched_or_bad_samples(costs, spans):
    with pytest.raises(ValueError, match="bare_equivalents"):
        bench.bare_equivalents(costs, spans)


def test_the_interleaved_probe_samples_around_every_simulation_call_and_changes_nothing():
    from pathlib import Path

    from twin.calibration import simulate
    from twin.calibration.logs import ExperimentLog
    from twin.plant.params import PRESETS

    p = PRESETS["paper"]
    n = 200
    u = np.column_stack([np.full(n, 60.0), np.zeros(n)])
    lg = ExperimentLog(Path("x"), np.arange(n) * p.control_period, u, np.zeros((n, 2)), "yaw")
    sets = [p, p.replace(Kpp=0.002)]
    plain = simulate.LogSimulator(lg).run(sets)
    real = simulate.LogSimulator.run
    probe = bench.InterleavedProbe(steps=100)
    with probe.around():
        assert simulate.LogSimulator.run is not real
        sim = simulate.LogSimulator(lg)
        runs = [sim.run(sets), sim.run(sets[:1])]
    assert simulate.LogSimulator.run is real
    assert np.array_equal(runs[0], plain) and np.array_equal(runs[1], plain[:1])
    # one sample before, one before each call, one after: 4 samples around 3 spans
    assert len(probe.costs) == 4 and len(probe.spans) == 3
    assert probe.set_steps == 3 * (n - 1) * p.physics_substeps
    assert probe.cpu > 0 and probe.work() > 0
    assert probe.per_step() == pytest.approx(probe.work() / probe.set_steps)
    # the physical structure's path (its physics substeps a log sample counted)
    aero = PRESETS[bench.PHYSICAL]
    if bench._has_physical():
        m = 100
        ua = np.column_stack([np.full(m, 8.0), np.full(m, 4.0)])
        la = ExperimentLog(Path("a"), np.arange(m) * aero.control_period, ua, np.zeros((m, 2)))
        physical = bench.InterleavedProbe(steps=100)
        with physical.around():
            simulate.LogSimulator(la).run([aero])
        assert len(physical.costs) == 3 and physical.set_steps == (m - 1) * aero.physics_substeps
    # restored when the block raises, too
    with pytest.raises(RuntimeError, match="boom"), bench.InterleavedProbe(100).around():
        raise RuntimeError("boom")
    assert simulate.LogSimulator.run is real


def test_apart_is_the_larger_over_the_smaller_for_a_ratio_and_its_inverse():
    assert bench.apart(1.0, 1.1) == pytest.approx(0.1) == pytest.approx(bench.apart(1.1, 1.0))
    assert bench.apart(0.5, 0.4) == pytest.approx(bench.apart(2.0, 2.5))
    for a, b in ((0.0, 1.0), (1.0, math.nan), (-1.0, -1.0)):
        with pytest.raises(ValueError, match="apart"):
            bench.apart(a, b)


def test_repeat_table_marks_figures_apart_beyond_the_limit_and_one_sided_ones():
    a = {"loop": 4.06, "logging": 1.36, "calibrate, CPU s": 54.0, "only A": 1.0}
    b = {"loop": 4.08, "logging": 1.41, "calibrate, CPU s": 44.6, "only B": 2.0}
    rows = bench.repeat_table(a, b)
    assert rows[0].startswith("| figure | run A | run B | apart | within 10 % |")
    by = {r.split(" | ")[0][2:]: r for r in rows[2:]}
    assert by["loop"].endswith("| 0.5 % | yes |")
    assert by["logging"].endswith("| 3.7 % | yes |")
    assert by["calibrate, CPU s"].endswith("| 21.1 % | **no** |")
    assert by["only A"].endswith("| 1 | — | — | — |") and "| — | 2 |" in by["only B"]
    assert list(by) == ["loop", "logging", "calibrate, CPU s", "only A", "only B"]


def test_goals_keep_rows_and_figures():
    g = bench.Goals()
    g.append("| x | 1 | — | met |")
    g.figure("x", np.float64(1.5))
    assert g.rows == ["| x | 1 | — | met |"] and g.figures == {"x": 1.5}
    assert type(g.figures["x"]) is float


def test_repeat_check_runs_the_sections_twice_and_reports_how_far_apart(tmp_path):
    out = tmp_path / "bench.md"
    assert bench.main(["--quick", "--repeat-check", "--sections", "e", "--out", str(out)]) == 0
    text = out.read_text()
    sec = text[text.index("## Run to run (`--repeat-check`)"):]
    assert "| `heli2dof --version`, CPU s |" in sec and "| `heli2dof --help`, CPU s |" in sec
    assert "The largest difference: — among the ratios, " in sec


def test_repeat_section_counts_wall_seconds_among_the_seconds():
    a = {"loop": 4.0, "calibrate, wall s": 40.0, "calibrate, CPU s": 60.0}
    b = {"loop": 4.0, "calibrate, wall s": 50.0, "calibrate, CPU s": 61.0}
    sec = "\n".join(bench.repeat_section(a, b))
    assert "| calibrate, wall s | 40 | 50 | 25.0 % | **no** |" in sec
    assert "The largest difference: 0.0 % among the ratios, 25.0 % among the figures in " \
           "seconds" in sec


def test_logging_and_sweep_take_enough_pairs_for_their_interval():
    # their pair ratios scatter by 8-12 % and in stretches (the docstring's evidence): 10
    # logging pairs and 8 sweep rounds gave intervals of +-9.9 % and +-4.5 % idle
    args = bench.parser().parse_args([])
    assert args.log_repeats >= 30 and args.batch_repeats >= 16
    assert not args.repeat_check


def test_logging_parts_pair_each_run_within_its_own_part():
    import argparse

    args = argparse.Namespace(quick=False, log_repeats=5)
    parts = bench.LoggingParts(args, chunks=2)
    assert parts.chunks == 2 and bench.chunk_sizes(parts.rounds, parts.chunks) == [2, 3]
    # two parts taken at different speeds of the machine: off on off on off | off on off ...
    parts.parts = [{"on:proc": [2.2, 2.6], "off:proc": [1.0, 1.2, 1.4]},
                   {"on:proc": [6.0, 6.0, 6.6], "off:proc": [3.0, 3.0, 3.0, 3.6]}]
    on, off = parts.pairs("proc")
    # the last off of a part never pairs with the next part's first on
    assert np.allclose(on, [2.2, 2.6, 6.0, 6.0, 6.6])
    assert np.allclose(off, [1.1, 1.3, 3.0, 3.0, 3.3])
    assert bench.pair_ratio(on, off).value == pytest.approx(2.0, rel=0.01)
    assert parts.runs("off", "proc").size == 7
    # quick: one run; never more parts than runs
    assert bench.LoggingParts(argparse.Namespace(quick=True, log_repeats=30), 4).chunks == 1


def test_the_step_only_bound_steps_the_sweeps_own_physics_again():
    sweep = bench.sweep_loop_case(8, 0.01)
    bound = bench.step_only_case(sweep)
    bt = sweep.made[0]
    end = bt._batch.state.copy()        # the replay's end: the loop's, bit for bit
    cpu, replay, steps = bound(False)
    assert steps == 10 * 8 and cpu[0] > 0 and np.isnan(replay).all()
    np.testing.assert_array_equal(bt._batch.state, end)
    _, replay, _ = bound(True)
    assert (replay > 0).all()
    np.testing.assert_array_equal(bt._batch.state, end)


def test_a_calibrate_row_by_wall_or_by_cpu_prints_the_other_figure_and_the_load():
    """A row judged on the wall time prints the process CPU and the load beside it, and one
    judged on process CPU the wall time: each decides on its own figure."""
    probe = bench.InterleavedProbe(steps=10)
    probe.costs, probe.spans, probe.set_steps = [1e-6, 1e-6], [150.0], 10_000_000
    by_wall = bench._calibrate_row("physical", 120.0, 100.0, probe, by_wall=True)
    by_cpu = bench._calibrate_row("ideal", 120.0, 100.0, probe)
    assert "≤ 120 s (wall;" in by_wall and "100.0 s (150.0 s process CPU; load" in by_wall
    assert by_wall.rstrip(" |").endswith(bench._ok(True))
    assert "≤ 120 s (process CPU;" in by_cpu and "150.0 s (100.0 s wall; load" in by_cpu
    assert by_cpu.rstrip(" |").endswith(bench._ok(False))


def test_both_calibrate_rows_are_judged_on_their_wall_time(monkeypatch):
    """Both fits' rollouts run on the process's cores (their threads do the work): section
    (d) judges the 30 s row and the physical row on the wall time, and a wall time over the
    goal is not met even where the process CPU is under it."""
    def fit(wall: float, cpu: float, fit_percent: object):
        def run(seconds: float, tmp: object, probe: object) -> tuple:
            probe.costs, probe.spans, probe.set_steps = [1e-6, 1e-6], [cpu], 1_000_000
            return wall, cpu, fit_percent
        return run

    monkeypatch.setattr(bench, "calibrate_fit", fit(59.0, 70.0, 99.0))
    monkeypatch.setattr(bench, "calibrate_physical_fit",
                        fit(121.0, 110.0, {"pitch": 98.0, "yaw": 99.0}))
    goals = bench.Goals()
    bench._calibrate_section(argparse.Namespace(quick=False), [], goals)
    ideal, physical = goals.rows
    assert "≤ 60 s (wall;" in ideal and "59.0 s (70.0 s process CPU" in ideal
    assert ideal.rstrip(" |").endswith(bench._ok(True))
    assert "≤ 120 s (wall;" in physical and "121.0 s (110.0 s process CPU" in physical
    assert physical.rstrip(" |").endswith(bench._ok(False))


def test_window_clock_splits_a_chunks_time_over_the_windows_it_ends(monkeypatch):
    """The compiled path reports once per chunk: the windows a report ends share the time
    since the last tick by steps, and every window reads a positive time."""
    clock = bench._WindowClock()
    times = iter([0.0, 1.0, 3.0])
    monkeypatch.setattr(bench.time, "thread_time", lambda: next(times))
    clock.start({}, None)
    clock.update(98)    # steps 0..98 in 1 s: window [0, 49] ends (the rest goes on)
    clock.update(199)   # to 3 s: windows [50, 99], [100, 149], [150, 199], from the tick
    w = np.diff(clock.ticks)
    np.testing.assert_allclose(w, [50 / 99, *[(3.0 - 50 / 99) / 3] * 3])
    assert clock.ticks[-1] == 3.0
