"""The physical fit's cheaper whole-log phase (docs/calibration.md section 10): its Jacobian
columns at the coarser step agree with the twin's step to first order while its residual
stays the twin's, and what the whole logs do not excite is held before their refit (no
column of it in that refit, no second refit after a tie round holds it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twin.calibration.fit import LogFit, _Problem, _State
from twin.calibration.logs import ExperimentLog
from twin.plant.params import PRESETS
from twin.plant.twin import Twin

AERO = PRESETS["quanser-aero"]


def _log() -> ExperimentLog:
    """3 s of both axes free: 10 V main from 0.1 s, 8 V tail from 1.5 s (never reversed)."""
    u = np.zeros((1500, 2))
    u[50:, 0] = 10.0
    u[750:, 1] = 8.0
    return _twin_log(AERO, u, "free.log")


def _twin_log(params, u: np.ndarray, name: str) -> ExperimentLog:
    """The log of ``params``' twin from level rest under the (T, 2) voltages ``u``: the
    angles before each step."""
    tw = Twin(params)
    tw.reset(0.0, 0.0)
    y = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        y[k] = tw.state[:2]
        tw.step(uk)
    return ExperimentLog(Path(name), np.arange(len(u)) * params.control_period, u, y, None)


NAMES = ["Dp", "thrust_pitch", "drag_pitch", "thrust_yaw", "Jy"]


def test_coarse_jacobian_columns_match_the_twin_s_step_and_the_residual_is_the_twin_s() -> None:
    lg = _log()
    start = AERO.replace(Dp=1.3 * AERO.Dp, thrust_yaw=0.8 * AERO.thrust_yaw)
    fine = _Problem([lg], AERO, True, NAMES, start)
    coarse = _Problem([lg], AERO, True, NAMES, start, jac_substeps=1)
    assert AERO.physics_substeps == 2 and coarse.jac_sims is not None
    x = fine.x_of(start)
    assert np.array_equal(coarse.fun(x), fine.fun(x))          # the twin's own step
    jf, jc = fine.jac(x), coarse.jac(x)
    rel = np.linalg.norm(jc - jf, axis=0) / np.linalg.norm(jf, axis=0)
    assert rel.max() < 0.05, dict(zip(NAMES, rel, strict=True))
    before = coarse.nfev
    assert np.array_equal(coarse.jac(x), jc) and coarse.nfev == before     # kept


def test_what_the_whole_logs_do_not_excite_is_held_before_their_refit() -> None:
    lg = _log()
    fit = LogFit([lg], AERO, starts=1)
    names = [*NAMES, "thrust_reverse_pitch", "thrust_reverse_yaw"]
    moved = AERO.replace(thrust_reverse_pitch=1.2)      # a value the windows left
    state, problem = fit.hold_unexcited(_State(names, None, moved))
    assert problem is None and state.names == NAMES
    assert state.current.thrust_reverse_pitch == AERO.thrust_reverse_pitch   # at base
    held = {t.held: t for t in fit.ties}
    assert set(held) == {"thrust_reverse_pitch", "thrust_reverse_yaw"}
    assert all("do not excite" in t.reason and not t.with_ for t in held.values())
    # nothing left to hold: the problem (its Jacobian at the state) is reused by the refit
    again, problem = fit.hold_unexcited(state)
    assert again.names == NAMES and problem is not None
    n = problem.nfev
    problem.jac(problem.x_of(state.current))
    assert problem.nfev == n


def test_a_solve_leaves_its_last_jacobian_until_it_is_read() -> None:
    """scipy computes a Jacobian at the last point it accepts and then stops at the budget:
    that one is computed only when read, the same floats as scipy's own."""
    from scipy.optimize import least_squares

    lg = _log().head(600)
    start = AERO.replace(Dp=1.3 * AERO.Dp, thrust_pitch=0.9 * AERO.thrust_pitch)
    names = ["Dp", "thrust_pitch", "drag_pitch"]
    eager = _Problem([lg], AERO, True, names, start)
    x0 = eager.x_of(start)
    ref = least_squares(eager.fun, x0, jac=eager.jac, bounds=(eager.lo, eager.hi),
                        method="trf", x_scale="jac", max_nfev=3, ftol=1e-9, xtol=1e-9,
                        gtol=1e-9)
    lazy = _Problem([lg], AERO, True, names, start)
    sol = lazy.solve(x0, max_nfev=3)
    assert np.array_equal(sol.x, ref.x) and sol.cost == ref.cost
    assert sol.get("jac") is None                            # not computed yet
    assert lazy.nfev == eager.nfev - len(names)              # its columns not simulated
    assert np.array_equal(sol.jac, ref.jac)                  # read: scipy's own floats
    assert lazy.nfev == eager.nfev


def test_a_set_simulated_again_in_the_same_place_comes_from_the_kept_rows() -> None:
    """The budgets' Jacobian at the fitted point holds the last refit's columns and more:
    only the new ones (and the batch's set 0, whose model stat every set shares) are
    simulated, and the result is a fresh simulation's bit for bit."""
    from twin.calibration.fit import _Residuals

    lg = _log().head(600)
    start = AERO.replace(Dp=1.3 * AERO.Dp, thrust_yaw=0.8 * AERO.thrust_yaw)
    kept = _Residuals()
    first = _Problem([lg], AERO, True, NAMES, start, residuals=kept)
    first.jac(first.x_of(start))
    assert first.nfev == len(NAMES) + 1 and kept.simulated == first.nfev
    wider = [*NAMES, "drag_yaw", "rotor_inertia_yaw"]
    again = _Problem([lg], AERO, True, wider, start, residuals=kept)
    fresh = _Problem([lg], AERO, True, wider, start)
    x = again.x_of(start)
    assert np.array_equal(again.jac(x), fresh.jac(x))
    assert again.nfev == 1 + 2 and fresh.nfev == len(wider) + 1
    # another physics step is another place
    coarse = _Problem([lg], AERO, True, NAMES, start, substeps=1, residuals=kept)
    coarse.fun(coarse.x_of(start))
    assert coarse.nfev == 1


@pytest.mark.parametrize(("lock", "backlash"), [(None, True), ("yaw", True), (None, False)])
def test_one_set_on_its_own_data_is_the_batch_s_set_bit_for_bit(lock, backlash,
                                                               monkeypatch) -> None:
    """A fit's residual evaluations simulate one set: stepped on its own ``MjData`` (no
    batch), the same floats as in a batch, angles and rotor speeds."""
    from twin.calibration import simulate
    from twin.calibration.simulate import LogSimulator

    lg = _log().head(700)
    if lock is not None:
        lg = ExperimentLog(lg.path, lg.t, lg.u, lg.y, lock)
    p = AERO.replace(Dp=1.2 * AERO.Dp, thrust_yaw=0.9 * AERO.thrust_yaw)
    sim = LogSimulator(lg, backlash=backlash)
    sim.rollout = False                         # the stepped paths (the rollout's: below)
    both = sim.run([p, AERO])
    w_both = sim.speeds.copy()

    def no_batch(*args: object, **kwargs: object) -> None:
        raise AssertionError("one set built a mujoco.batch")

    monkeypatch.setattr(simulate.mjbatch, "Batch", no_batch)
    one = sim.run([p])
    assert one.shape == (1, lg.n, 2)
    assert np.array_equal(one[0], both[0]) and np.array_equal(sim.speeds[0], w_both[0])
    assert not np.array_equal(one[0], both[1])


@pytest.mark.parametrize(("lock", "backlash"), [(None, True), ("yaw", True), (None, False)])
def test_a_log_rolled_out_with_the_glue_in_mujoco_s_step_is_the_stepped_log(lock, backlash
                                                                            ) -> None:
    """The physical log as ``Batch.rollout`` calls, the glue as MuJoCo's control callback
    (no Python per physics step): the stepped path's angles and rotor speeds bit for bit,
    for one set and a batch, across the rollout's chunks; the callback is gone after."""
    import mujoco

    from twin.calibration import simulate
    from twin.calibration.simulate import LogSimulator
    from twin.plant.glue import AVAILABLE

    if not AVAILABLE:
        pytest.skip("the rollout path needs numba (the fast extra)")
    lg = _log().head(700)
    if lock is not None:
        lg = ExperimentLog(lg.path, lg.t, lg.u, lg.y, lock)
    sets = [AERO.replace(Dp=1.2 * AERO.Dp, thrust_yaw=0.9 * AERO.thrust_yaw), AERO,
            AERO.replace(drag_pitch=1.1 * AERO.drag_pitch)]
    stepped = LogSimulator(lg, backlash=backlash)
    stepped.rollout = False
    rolled = LogSimulator(lg, backlash=backlash)
    assert rolled.rollout and rolled._rolls([AERO])
    for group in (sets[:1], sets):
        a, wa = stepped.run(group), stepped.speeds.copy()
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(simulate, "ROLLOUT_SAMPLES", 256)        # three chunks of the log
            mp.setattr(LogSimulator, "_run_physical_one", None)  # no stepped set
            b, wb = rolled.run(group), rolled.speeds
        assert np.array_equal(a, b) and np.array_equal(wa, wb)
        assert mujoco.get_mjcb_control() is None


def test_a_rolled_out_set_whose_physics_warns_runs_again_stepped(monkeypatch) -> None:
    """A rollout stops a set whose warning counters rise (here MuJoCo's unstable-qacc
    reset), where a step goes on: that set runs again through the stepped path, so the
    result is the stepped path's."""
    from twin.calibration.simulate import LogSimulator
    from twin.plant.glue import AVAILABLE

    if not AVAILABLE:
        pytest.skip("the rollout path needs numba (the fast extra)")
    lg = _log().head(700)
    wild = AERO.replace(rotor_inertia_pitch=1e-14, motor_gain_pitch=50.0)
    stepped = LogSimulator(lg)
    stepped.rollout = False
    a = stepped.run([AERO, wild])
    rolled = LogSimulator(lg)
    again: list[int] = []
    real = LogSimulator._run_physical_one

    def spy(self: LogSimulator, *args: object) -> np.ndarray:
        again.append(1)
        return real(self, *args)

    monkeypatch.setattr(LogSimulator, "_run_physical_one", spy)
    b = rolled.run([AERO, wild])
    assert again == [1] and rolled.rollout
    assert np.array_equal(a, b) and np.array_equal(stepped.speeds, rolled.speeds)


def test_a_rolled_out_log_on_two_threads_is_the_one_thread_log(monkeypatch) -> None:
    """The rollout's batch spreads the sets over its threads, each stepping its own
    ``MjData`` (the glue in MuJoCo's step writes only the ``ctrl`` of the data it is
    called with): the one thread's angles and rotor speeds bit for bit, across chunks;
    one set takes one thread."""
    from twin.calibration import simulate
    from twin.calibration.simulate import LogSimulator
    from twin.plant.glue import AVAILABLE

    if not AVAILABLE:
        pytest.skip("the rollout path needs numba (the fast extra)")
    lg = _log().head(700)
    sets = [AERO.replace(Dp=AERO.Dp * (1 + 0.05 * i), thrust_yaw=AERO.thrust_yaw * (1 - 0.03 * i))
            for i in range(5)]
    threads: list[int] = []

    class Spy(simulate.mjbatch.Batch):
        def __init__(self, model: object, nsim: int, nthread: int = 0, **kw: object) -> None:
            threads.append(nthread)
            super().__init__(model, nsim, nthread, **kw)

    monkeypatch.setattr(simulate.mjbatch, "Batch", Spy)
    monkeypatch.setattr(simulate, "ROLLOUT_SAMPLES", 256)
    monkeypatch.setattr(LogSimulator, "_run_physical_one", None)     # no stepped set
    runs = {}
    for n in (1, 2):
        sim = LogSimulator(lg, rollout_threads=n)
        runs[n] = (sim.run(sets), sim.speeds.copy())
    assert threads == [1, 2]
    assert np.array_equal(runs[1][0], runs[2][0]) and np.array_equal(runs[1][1], runs[2][1])
    one = LogSimulator(lg, rollout_threads=2).run(sets[:1])
    assert threads[-1] == 1 and np.array_equal(one[0], runs[1][0][0])


def test_a_rollout_plan_keeps_both_threads_busy_and_runs_each_sample_once() -> None:
    """On two threads each call runs an even number of sets while more than one is left
    (those furthest behind), so that neither thread waits for the odd set out; every set
    runs every sample once, in order; one thread takes all the sets."""
    from twin.calibration import simulate
    from twin.calibration.simulate import _rollout_plan

    n, chunk = 3 * simulate.ROLLOUT_SAMPLES + 91, simulate.ROLLOUT_SAMPLES
    for k_sets, threads in ((5, 2), (3, 2), (2, 2), (1, 1), (5, 1), (7, 3)):
        done, failed = np.zeros(k_sets, dtype=np.int64), np.zeros(k_sets, dtype=bool)
        calls = []
        while True:
            rows, count = _rollout_plan(done, failed, n, threads)
            if not len(rows):
                break
            assert 0 < count <= chunk and (done[rows] + count <= n).all()
            calls.append(len(rows))
            done[rows] += count
        assert (done == n).all()
        if threads == 1:
            assert set(calls) == {k_sets}
        else:
            assert all(c % threads == 0 for c in calls[:-1]) or k_sets <= threads, calls
    failed = np.array([False, True, False])
    rows, _ = _rollout_plan(np.zeros(3, dtype=np.int64), failed, n, 2)
    assert rows.tolist() == [0, 2]                       # a failed set stops


def test_sets_of_other_gear_slacks_share_set_0_s_model_and_are_their_own_twins() -> None:
    """B1 and B2 are written into the gear servos' and slack joints' ranges of set 0's
    compiled model, as the compiler writes them: no model compiled per slack (a fit's
    Jacobian column of B2), and each set re-simulates its own twin's log bit for bit."""
    from twin.calibration.simulate import LogSimulator

    u = np.zeros((300, 2))
    u[20:150, 0] = 12.0
    u[100:250, 1] = -8.0
    sets = [AERO, AERO.replace(B2=1.7 * AERO.B2), AERO.replace(B1=0.6 * AERO.B1, B2=0.5 * AERO.B2)]
    logs = [_twin_log(p, u, "slack.log") for p in sets]
    assert not np.array_equal(logs[0].y, logs[1].y)
    sim = LogSimulator(logs[0])
    out = sim.run(sets)
    assert len(sim._templates) == 1
    for i, lg in enumerate(logs):
        assert np.array_equal(out[i], lg.y), i


def test_a_copy_checks_what_changed_and_every_relation_as_construction_does() -> None:
    """``HeliParams.replace`` validates the changed fields and the relations only (a fit
    makes thousands of copies): the same set as ``dataclasses.replace``, which validates
    every field, and the same first error, for each kind of rule."""
    import dataclasses

    from twin.plant.params import ParameterError

    base = AERO.replace(control_rate_hz=500.0)
    good = [{"Dp": 1.3 * base.Dp, "B2": 0.9 * base.B2, "beam_tilt": 0.1, "L": -0.002},
            {"name": "moved", "physics_substeps": 3}, {"Kpp": 2.0 * base.Kpp}, {}]
    bad = [{"Jp": -1.0}, {"Dp": float("nan")}, {"m": "heavy"}, {"physics_substeps": 2.5},
           {"pitch_max": base.pitch_min - 0.1}, {"beam_ixx": 10.0 * base.beam_iyy},
           {"pitch_spring": 1e9}, {"physics_substeps": 10**6}, {"thrust_pitch": 0.0},
           {"structure": "other"}, {"Dp": -1.0, "pitch_max": base.pitch_min - 0.1},
           {"Kpp": 0.0, "Kpy": 0.0}, {"h": 2.0}]
    for change in good:
        got, want = base.replace(**change), dataclasses.replace(base, **change)
        assert got == want and type(got) is type(want) and list(vars(got)) == list(vars(want))
        assert got.replace(Dp=base.Dp) == dataclasses.replace(want, Dp=base.Dp)
    for change in bad:
        with pytest.raises(ParameterError) as want:
            dataclasses.replace(base, **change)
        with pytest.raises(ParameterError) as got:
            base.replace(**change)
        assert str(got.value) == str(want.value), change
    with pytest.raises(TypeError):
        base.replace(no_such_field=1.0)


def test_the_rollout_threads_are_the_cores_the_process_may_use(monkeypatch) -> None:
    """By default as many threads as CPUs the process may run on (its affinity, not the
    machine's count); the environment variable or the argument set them."""
    from twin.calibration import simulate
    from twin.calibration.simulate import THREADS_ENV, LogSimulator

    lg = _log().head(50)
    monkeypatch.delenv(THREADS_ENV, raising=False)
    monkeypatch.setattr(simulate.os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
    assert LogSimulator(lg).rollout_threads == 3
    monkeypatch.setenv(THREADS_ENV, " 1 ")
    assert LogSimulator(lg).rollout_threads == 1
    assert LogSimulator(lg, rollout_threads=4).rollout_threads == 4
    monkeypatch.setenv(THREADS_ENV, "two")
    with pytest.raises(ValueError, match=THREADS_ENV):
        LogSimulator(lg)


def test_the_fit_does_not_import_scipy_signal_until_an_equation_error_start() -> None:
    """scipy.signal (about 1.3 s of CPU to import) serves only the ideal structure's
    equation-error start: a physical fit's process never imports it."""
    import subprocess
    import sys

    code = ("import sys, twin.cli.main, twin.calibration.calibrate, twin.calibration.fit; "
            "print('scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
