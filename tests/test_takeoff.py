"""Take-off from rest (twin.run.takeoff, ``simulate --start-from rest``): every law starts
from the pose the rig reports, along a quintic of bounded rate to the scenario's start, and
is judged against the reference it actually followed."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from _mavlink_support import client

from controllers import make_controller, make_reference
from controllers.base import Reference
from twin.cli.main import main as heli2dof
from twin.hal import open_rig
from twin.hal.loopback import serve_in_process, serve_in_thread
from twin.plant.params import PRESET_NAMES, load_params
from twin.run.takeoff import (
    POSE_TOLERANCE_RAD,
    TAKEOFF_ACCEL_RAD_S2,
    TAKEOFF_MIN_S,
    TAKEOFF_RATE_RAD_S,
    TakeOffError,
    TakeOffPlanner,
    quintic_coefficients,
)

RIG_PRESETS = [pytest.param(p, marks=pytest.mark.skipif(p not in PRESET_NAMES,
                                                        reason=f"no preset {p} yet"))
               for p in ("quanser-heli", "quanser-aero")]
LAWS = ("annibocc", "smc", "lqr", "pid")


def test_the_quintic_meets_position_rate_and_acceleration_at_both_ends() -> None:
    p0, v0, a0 = np.array([-0.7, 2.0]), np.array([0.1, -0.2]), np.array([0.3, 0.0])
    p1, v1, a1 = np.array([0.0, 0.0]), np.array([0.17, 0.35]), np.array([0.0, -1.0])
    T = 2.5
    c = quintic_coefficients(p0, v0, a0, p1, v1, a1, T)
    for t, (p, v, a) in ((0.0, (p0, v0, a0)), (T, (p1, v1, a1))):
        powers = np.array([t**i for i in range(6)])
        np.testing.assert_allclose(powers @ c, p, atol=1e-12)
        np.testing.assert_allclose(np.array([i * t**max(i - 1, 0) for i in range(6)]) @ c,
                                   v, atol=1e-12)
        np.testing.assert_allclose(
            np.array([i * (i - 1) * t**max(i - 2, 0) for i in range(6)]) @ c, a, atol=1e-12)


def test_the_transition_starts_at_the_pose_keeps_its_rate_and_joins_the_scenario() -> None:
    scenario = make_reference("paper")
    rest = load_params("quanser-heli").rest_pitch
    plan = TakeOffPlanner().plan(scenario, np.array([rest, 0.4, 0.0, 0.0]))
    assert plan.duration >= TAKEOFF_MIN_S
    assert plan.peak_rate() <= TAKEOFF_RATE_RAD_S * (1 + 1e-9)
    np.testing.assert_allclose(plan(0.0).y_d, [rest, 0.4], atol=1e-12)
    np.testing.assert_allclose(plan(0.0).yd_dot, [0.0, 0.0], atol=1e-12)
    T = plan.duration
    for name in ("y_d", "yd_dot", "yd_ddot"):   # continuous into the scenario, delayed by T
        np.testing.assert_allclose(getattr(plan(T - 1e-9), name), getattr(scenario(0.0), name),
                                   atol=1e-6)
        np.testing.assert_allclose(getattr(plan(T + 1.3), name),
                                   getattr(scenario(1.3), name), rtol=1e-12, atol=1e-15)
    ts = np.linspace(0.0, T, 2001)
    rates = np.array([plan(t).yd_dot for t in ts])
    assert np.max(np.abs(rates)) <= TAKEOFF_RATE_RAD_S * (1 + 1e-6)


def test_the_transition_keeps_the_acceleration_bound() -> None:
    # 0.41 rad of yaw (where an earlier run left the free-running rig): the rate bound alone
    # gave 1.54 s at 1.0 rad/s^2
    plan = TakeOffPlanner().plan(make_reference("paper"), np.array([0.0, 0.41, 0.0, 0.0]))
    assert plan.peak_accel() <= TAKEOFF_ACCEL_RAD_S2 * (1 + 1e-9)
    assert plan.peak_rate() <= TAKEOFF_RATE_RAD_S * (1 + 1e-9)
    assert plan.describe()["peak_accel_rad_s2"] == plan.peak_accel()


@pytest.mark.parametrize("yaw0", [0.41, -0.6])
def test_pid_keeps_well_inside_its_bound_through_a_yaw_take_off_on_the_aero(yaw0) -> None:
    """The cause of the AERO's real-time take-off breaches: PID lagged the transition by
    0.96 k_a on sim: at 1 rad/s^2 (rotor lag, saturated motors); the link's delay then took
    it over. With the acceleration bound it stays within 0.8 k_a (measured 0.68-0.71)."""
    from twin.run.loop import run_closed_loop, summarize
    from twin.run.scenario import scenario_k_a

    plant = load_params("quanser-aero")
    ctl = make_controller("pid", plant.model(), plant.control_period)
    rig = open_rig("sim:", params=plant, initial_state=np.array([plant.rest_pitch, yaw0, 0, 0]))
    res = run_closed_loop(ctl, rig, make_reference("paper"), 0.5, takeoff=TakeOffPlanner())
    tk = summarize(res, scenario_k_a(ctl))["takeoff"]
    assert tk["completed"] and tk["steps"] > 0
    assert max(tk["max_error_over_ka"]) < 0.8, tk


def test_a_rig_still_falling_onto_its_stop_gets_a_transition_within_the_bound() -> None:
    # the free-running twin armed while it fell: -0.59 rad at -3 rad/s; the planner
    # refused ("no transition of at most 20 s ... keeps the rate within 0.5 rad/s")
    plan = TakeOffPlanner().plan(make_reference("paper"), np.array([-0.5875, 0.0, -3.0, 0.2]))
    np.testing.assert_allclose(plan(0.0).y_d, [-0.5875, 0.0], atol=1e-12)
    np.testing.assert_allclose(plan(0.0).yd_dot, [-0.25, 0.2], atol=1e-12)
    assert plan.peak_rate() <= TAKEOFF_RATE_RAD_S * (1 + 1e-9)


def test_no_transition_when_the_rig_is_already_at_the_scenario_start() -> None:
    plan = TakeOffPlanner().plan(make_reference("paper"), np.zeros(4))
    assert plan.duration == 0.0 and plan.steps(1e-3) == 0


def test_a_pose_too_far_for_the_longest_transition_is_refused() -> None:
    with pytest.raises(TakeOffError, match="--start-from zero"):
        TakeOffPlanner().plan(make_reference("paper"), np.array([0.0, 40.0, 0.0, 0.0]))

    class Fast:   # a scenario that starts faster than the rate bound
        def __call__(self, t: float) -> Reference:
            return Reference(np.array([t, 0.0]), np.array([1.0, 0.0]), np.zeros(2))

    with pytest.raises(TakeOffError):
        TakeOffPlanner().plan(Fast(), np.array([-0.5, 0.0, 0.0, 0.0]))


def test_sim_starts_at_the_scenario_start_so_rest_changes_nothing(tmp_path) -> None:
    docs = {}
    for mode in ("rest", "zero"):
        path = tmp_path / f"{mode}.json"
        assert heli2dof(["simulate", "--duration", "0.5", "--no-rrd", "--quiet",
                         "--start-from", mode, "--summary", str(path)]) == 0
        docs[mode] = json.loads(path.read_text())
    assert docs["rest"]["takeoff"]["steps"] == 0 and "takeoff" not in docs["zero"]
    for key in ("rms_error_rad", "max_abs_error_rad", "input_total_variation", "steps"):
        assert docs["rest"][key] == docs["zero"][key]


def _wait_at_rest(port: int, rest: float, timeout: float = 10.0) -> bool:
    """Watch the free-running twin as a ground station (ATTITUDE) until it rests (on its
    pitch stop, or hanging); False if it still swings after ``timeout`` (the AERO's
    pendulum, zeta ~ 0.06, on a machine too loaded to run it at real time)."""
    gs = client(port, sysid=254)
    try:
        t_end = time.monotonic() + timeout
        still = 0
        while time.monotonic() < t_end:
            gs.send(gs.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
            for m, _ in gs.poll(0.1):
                if m.get_type() == "ATTITUDE":
                    # the AERO's pendulum swings down slowly (zeta ~ 0.06): near enough
                    still = still + 1 if (abs(m.pitch - rest) < 0.05
                                          and abs(m.pitchspeed) < 0.05) else 0
            if still >= 10:
                return True
        return False
    finally:
        gs.close()


def _check_takeoff(law: str, preset: str, s: dict, rc: int, *, real_time: bool,
                   at_rest: bool = True, gain_set: str | None = None) -> None:
    plant = load_params(preset)
    tk = s["takeoff"]
    assert abs(tk["from_pose_rad"][0] - plant.rest_pitch) < 0.06 or not at_rest, (law, tk)
    # a rig resting at the scenario's start needs no transition (the AERO's pendulum hangs
    # level, within an encoder count); one resting on a stop does
    away = max(abs(v) for v in tk["from_pose_rad"]) > POSE_TOLERANCE_RAD
    assert (tk["steps"] > 0) == away, (law, tk)
    assert tk["peak_rate_rad_s"] <= TAKEOFF_RATE_RAD_S * (1 + 1e-9)
    assert rc == (0 if s["outcome"] == "completed" else 1)
    if gain_set is None:
        return   # no gain set of the law keeps this preset's bound from x(0) = 0 on sim:
        # either: a breach is not the take-off's doing (docs/results.md: ANNIBOCC on
        # quanser-aero)
    behind = s["samples_missed"] > 0.01 * (tk["steps"] + s["steps"]) or \
        s["stop_reason"].startswith(("RigWatchdogTripped", "LinkLost"))
    if real_time and behind:
        # a loaded machine: the host fell behind the rig (it saw the plant late), so its
        # tracking is not the take-off's; the take-off must still not breach at once
        assert tk["steps"] > 100 or tk["completed"], (law, s["stop_reason"])
        return
    assert tk["completed"] and tk["constraint_breaches"] == 0, (law, s["stop_reason"])
    assert s["constraint_breaches"] == 0 and not s["stopped_early"], (law, s["outcome"])
    assert "breached" not in s["outcome"], (law, s["outcome"])


@pytest.mark.network
@pytest.mark.parametrize("preset", RIG_PRESETS)
def test_every_law_takes_off_from_rest_on_the_lockstep_served_twin(tmp_path, preset) -> None:
    """Deterministic: the served twin starts resting on its stop (lockstep starts at
    x(0) = 0 otherwise, which hid the problem)."""
    plant = load_params(preset)
    rest = np.array([plant.rest_pitch, 0.0, 0.0, 0.0])
    with serve_in_thread(plant, lockstep=True, initial_state=rest) as server:
        uri = f"udpout:127.0.0.1:{server.address[1]}"
        for law in LAWS:
            path = tmp_path / f"{law}.json"
            gains = _tracking_gain_set(law, preset)
            rc = heli2dof(["simulate", "--rig", uri, "--params", preset, "--controller", law,
                           *_gain_option(gains), "--duration", "1", "--no-rrd", "--quiet",
                           "--summary", str(path)])
            _check_takeoff(law, preset, json.loads(path.read_text()), rc, real_time=False,
                           gain_set=gains)


@pytest.mark.network
@pytest.mark.parametrize("preset", RIG_PRESETS)
def test_every_law_takes_off_from_rest_on_the_free_running_served_twin(tmp_path, preset
                                                                       ) -> None:
    # the rig rests on its stop at -40.5 deg: ANNIBOCC exited 2 ("output constraint breached
    # on pitch axis at t=0 s: |z1|=0.707 rad") and PID breached 796 steps
    plant = load_params(preset)
    # the 2 s rig watchdog: this test is about the take-off, and a loaded machine stalls
    # the host for tens of ms (the 50 ms watchdog has its own tests)
    with serve_in_process("--params", preset, "--watchdog-ms", "2000") as rig:
        for law in LAWS:
            at_rest = _wait_at_rest(rig.port, plant.rest_pitch)
            assert at_rest or preset != "quanser-heli"   # the heli settles on its stop
            path = tmp_path / f"{law}.json"
            gains = _tracking_gain_set(law, preset)
            for _ in range(3):
                rc = heli2dof(["simulate", "--rig", rig.uri, "--params", preset,
                               "--controller", law, *_gain_option(gains), "--duration", "1",
                               "--no-rrd", "--quiet",
                               "--max-missed", "1000000", "--summary", str(path)])
                if path.exists():
                    break
                # the last run ended on a stop whose disarm went unanswered (a loaded
                # machine): its session lasts until the rig's owner-loss time
                time.sleep(2.0)
            _check_takeoff(law, preset, json.loads(path.read_text()), rc, real_time=True,
                           at_rest=at_rest, gain_set=gains)


def _tracks_on_sim(law: str, preset: str, gain_set: str | None = None) -> bool:
    """Whether ``law`` (with ``gain_set``, else its default for ``preset``) keeps
    ``preset``'s bound on ``sim:`` from the scenario's start."""
    from controllers.registry import controller_entry
    from twin.run.loop import run_closed_loop, summarize
    from twin.run.scenario import scenario_k_a

    plant = load_params(preset)
    _, gains = controller_entry(law).gain_set(gain_set, preset)
    ctl = make_controller(law, plant.model(), plant.control_period, **gains)
    res = run_closed_loop(ctl, open_rig("sim:", params=plant), make_reference("paper"), 2.0)
    return summarize(res, scenario_k_a(ctl))["constraint_breaches"] == 0


def _tracking_gain_set(law: str, preset: str) -> str | None:
    """The first of the law's gain sets (its default for ``preset`` first) that keeps
    ``preset``'s bound on ``sim:``, as a lab would pick its gains for a new rig (LQR+I
    needs ``paper-tuned`` on quanser-aero); ``None`` if none does (then a breach is not
    the take-off's doing)."""
    from controllers.registry import controller_entry

    entry = controller_entry(law)
    first, _ = entry.gain_set(None, preset)
    for name in (first, *(n for n in entry.gain_sets if n != first)):
        if _tracks_on_sim(law, preset, name):
            return name
    return None


def _gain_option(gain_set: str | None) -> list[str]:
    """simulate's ``--gain-set`` for ``gain_set`` (none for ``None``)."""
    return [] if gain_set is None else ["--gain-set", gain_set]


def test_a_run_that_stops_during_its_take_off_is_summarized_from_a_streamed_log() -> None:
    """simulate exited 70 (RunLogStreamed) when a real-time run stopped during the take-off:
    the streamed log's figures were split at the planned transition, summarize asked for the
    rows it had."""
    from controllers.errors import ControllerError
    from twin.run.loop import run_closed_loop, summarize
    from twin.run.scenario import scenario_k_a

    plant = load_params("quanser-heli")
    ctl = make_controller("pid", plant.model(), plant.control_period)
    compute = ctl.compute

    def failing(t, x, ref):
        if t > 0.05:
            raise ControllerError("stopped mid take-off")
        return compute(t, x, ref)

    ctl.compute = failing
    k_a = scenario_k_a(ctl)
    rig = open_rig("sim:", params=plant, initial_state=np.array([plant.rest_pitch, 0, 0, 0]))
    res = run_closed_loop(ctl, rig, make_reference("paper"), 1.0, takeoff=TakeOffPlanner(),
                          meta={"k_a": k_a}, keep_log=False)
    s = summarize(res, k_a)
    assert res.stopped_early and s["takeoff"]["steps"] == res.steps < 100
    assert not s["takeoff"]["completed"] and s["steps"] == 0
