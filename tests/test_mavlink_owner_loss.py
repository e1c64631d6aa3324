"""Owner loss, end to end, over real loopback sockets: a session ends at once when its
owner's TCP connection closes, and after the owner-loss time when the owner falls silent
(a stranger's heartbeat does not keep it alive); either way the outputs are zeroed, the
stop is sent, a STATUSTEXT says why and ``--stats`` counts it. The rig watchdog zeroes the
outputs at its period, not one control period late."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from _mavlink_support import NONCE, arm, client, controls_frame
from _support import wait_until

from twin.hal.loopback import serve_in_process, serve_in_thread
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.profile import ACTIVE_ARMED, DENY_IN_USE, STOP_CAUSES, STOP_MASK, STOP_SHIFT
from twin.hal.mavlink.server import RigServer
from twin.plant.params import load_params

pytestmark = pytest.mark.network

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
OWNER_LOST = next(code for code, name in STOP_CAUSES.items() if name == "owner-lost")


def _tcp(port: int) -> MavConnection:
    return MavConnection(f"tcp:127.0.0.1:{port}", system_id=255, component_id=190)


def _arm_until_accepted(c: MavConnection, nonce: int, seen: list) -> tuple[int, int]:
    """Arm ``c`` again at once on every refusal (event-driven: each resend follows the
    rig's answer, no sleep) until accepted; (ACCEPTED, arms sent), or the last result once
    a generous deadline passed (the machines are shared and loaded)."""
    t_end = time.monotonic() + 30.0
    sent = 0
    result = None
    while time.monotonic() < t_end:
        sent += 1
        result, _ = arm(c, nonce=nonce, seen=seen)
        if result == ACCEPTED:
            break
    return result, sent


@pytest.mark.parametrize("mode", [("--lockstep",), ()], ids=["lockstep", "real-time"])
def test_tcp_owner_close_ends_the_session_and_the_next_host_is_accepted_within_100_ms(
        tmp_path, mode) -> None:
    # the session outlived its owner's TCP connection: a second host was refused for 5 s
    # (real time) to 11 s (lockstep) and accepted only through "owner lost". The hand-over
    # is timed on the rig's own clock (rig --stats: the stop's wall_s, the arm's
    # armed_wall_s), from the close being seen to the next host's acceptance, so that the
    # test process's own scheduling before the close cannot count
    stats = tmp_path / "stats.json"
    with serve_in_process(*mode, "--stats", str(stats), listen="tcp:127.0.0.1:0") as rig:
        owner, second = _tcp(rig.port), _tcp(rig.port)
        assert arm(owner)[0] == ACCEPTED
        owner.send_raw(controls_frame(owner, (0.2, 0.1), flags=1 if mode else 0))
        seen: list = []
        # the next host is connected and refused while the owner holds the rig
        assert arm(second, nonce=NONCE + 1, seen=seen) == (DENIED, DENY_IN_USE)
        owner.close()            # a host killed mid-run: no disarm, the kernel closes it
        result, sent = _arm_until_accepted(second, NONCE + 1, seen)
        second.close()
        rig.finish()
    texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    assert result == ACCEPTED, (result, sent, texts, rig.stderr_tail)
    report = json.loads(stats.read_text())
    # the owner's close first (then the second host's close or the rig's shutdown; in
    # real time a watchdog trip may come before it)
    lost = [s for s in report["stops"] if s["cause"] == "owner-lost"]
    assert lost, (report["stops"], rig.stderr_tail)
    assert len(report["armed_wall_s"]) == 2, report["armed_wall_s"]
    handover = report["armed_wall_s"][1] - lost[0]["wall_s"]
    assert 0.0 <= handover < 0.1, (handover, sent, texts)


def _until(c: MavConnection, pred, timeout: float) -> list:
    """Messages received until one satisfies ``pred`` (or ``timeout``); they are returned."""
    seen: list = []
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        for m, _ in c.poll(0.02):
            seen.append(m)
            if pred(m):
                return seen
    return seen


def _stopped_owner_lost(m) -> bool:
    return (m.get_type() == "ACTUATOR_OUTPUT_STATUS" and not m.active & ACTIVE_ARMED
            and (m.active >> STOP_SHIFT) & STOP_MASK == OWNER_LOST)


@pytest.mark.parametrize("stranger_talks", [False, True],
                         ids=["silent owner", "silent owner, stranger heartbeats"])
def test_a_silent_owner_loses_the_session_with_outputs_zeroed_and_the_stop_sent(
        stranger_talks) -> None:
    # lockstep: no watchdog, so only the owner-loss path zeroes the outputs
    with serve_in_thread("paper", lockstep=True, owner_loss_s=0.4) as server:
        port = server.address[1]
        owner, stranger = client(port), client(port)
        assert arm(owner)[0] == ACCEPTED
        for k in range(5):
            owner.send_raw(controls_frame(owner, (0.5, -0.25), step=k))
            assert wait_until(lambda k=k: server.twin.steps == k + 1)
        assert server.armed and np.all(server.applied != 0.0)
        t0 = time.monotonic()
        texts: list[str] = []
        seen: list = []
        # a generous deadline: a stranger's heartbeat that kept the session alive would
        # never stop it (how soon the 0.4 s loss comes is a timing: tools/)
        while time.monotonic() - t0 < 30.0 and not any(map(_stopped_owner_lost, seen)):
            if stranger_talks:  # another ground station, the owner's default ids
                stranger.send(stranger.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
                stranger.send(stranger.mav.timesync_encode(0, 1))
                stranger.poll(0.0)
            seen += _until(owner, _stopped_owner_lost, 0.05)
        took = time.monotonic() - t0
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        report = server.report()
        assert not server.armed and server.session is None
        np.testing.assert_array_equal(server.applied, [0.0, 0.0])
    assert any(map(_stopped_owner_lost, seen)), ("no stop reached the silent owner",
                                                  report)
    assert took >= 0.3, took   # never before the owner-loss time (t0: after the last message)
    assert any("owner-lost" in t for t in texts), texts
    assert [s["cause"] for s in report["stops"]] == ["owner-lost"]


def test_the_watchdog_rule_zeroes_the_period_that_would_run_on_a_stale_command() -> None:
    # the period starting at `now` must not run on a command older than the limit at its
    # end: latch once age + T > watchdog_s, not once age > watchdog_s (a period late)
    server = RigServer("udpin:127.0.0.1:0", "paper", watchdog_s=0.05)
    try:
        T = server.period
        server.armed, server.last_command_wall = True, 0.0
        server._owner_heartbeat = server._armed_wall = 0.0
        server.command = np.array([3.0, 1.0])
        server.housekeeping(0.05 - T - 1e-4)
        assert not server.watchdog_latched
        server.housekeeping(0.05 - T + 1e-4)
        assert server.watchdog_latched
        np.testing.assert_array_equal(server.command, [0.0, 0.0])
        assert server.report()["watchdog_trips"][0]["command_age_s"] < 0.05
    finally:
        server.close()


def test_the_rig_watchdog_trips_at_its_period_not_one_late(tmp_path) -> None:
    """Over sockets, a 100 Hz rig (10 ms periods, so a trip one period late is 10 ms
    late): each trip comes when the last command is at most 50 ms old at the end of the
    zeroed period's predecessor, i.e. between 40 and 50 ms after the command; a watchdog a
    period late trips past 50 ms every time."""
    plant = load_params("paper").replace(control_rate_hz=100.0, name="paper-100hz")
    params, stats = tmp_path / "p.toml", tmp_path / "stats.json"
    plant.save(params)
    with serve_in_process("--params", str(params), "--stats", str(stats)) as rig:
        owner = client(rig.port)
        for trial in range(3):
            assert arm(owner, nonce=NONCE + trial)[0] == ACCEPTED
            for _ in range(20):   # 0.2 s of commands at 100 Hz
                owner.send_raw(controls_frame(owner, (0.1, 0.0), flags=0,
                                              nonce=NONCE + trial))
                owner.poll(0.01)
            _until(owner, lambda m: m.get_type() == "STATUSTEXT" and "watchdog" in m.text,
                   30.0)
            assert arm(owner, 0.0, nonce=NONCE + trial)[0] == ACCEPTED
        rig.finish()
    trips = json.loads(stats.read_text())["watchdog_trips"]
    ages = [t["command_age_s"] for t in trips]
    assert len(ages) == 3, (trips, rig.stderr_tail)
    # the rule the rig trips by: 50 ms less one 10 ms period (one period late: 50 ms)
    assert all(t["due_age_s"] == pytest.approx(0.04, abs=1e-9) for t in trips), trips
    assert all(a >= 0.04 - 1e-9 for a in ages), trips   # never early
    # how late a loaded machine wakes it is a timing, not asserted here:
    # tools/mavlink_check.py watchdog measures it


@pytest.mark.parametrize("kw", [{"watchdog_s": math.nan}, {"watchdog_s": 0.0},
                                {"watchdog_s": -0.05}, {"watchdog_s": math.inf},
                                {"owner_loss_s": math.nan}, {"owner_loss_s": 0.0}])
def test_the_server_refuses_a_watchdog_or_owner_loss_that_is_not_a_positive_time(kw) -> None:
    # the CLI refuses --watchdog-ms nan; the library took it, and a NaN watchdog never
    # trips (every comparison with NaN is False): refused at construction, no socket bound
    from twin.hal.base import RigError

    name = next(iter(kw))
    with pytest.raises(RigError, match=f"{name} must be a finite number of seconds > 0"):
        RigServer("udpin:127.0.0.1:0", "paper", **kw)
