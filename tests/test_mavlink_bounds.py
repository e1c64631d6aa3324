"""What an unsigned peer can make the rig remember is bounded: anyone may arm an idle
unsigned rig and disarm it again, and every session's opening and stop is an event the
rig's stats log; each log keeps its newest entries and counts the ones it let go."""

from __future__ import annotations

import time

import pytest
from _mavlink_support import NONCE, client, paper_run
from _support import wait_until

from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.bounded import EventLog
from twin.hal.mavlink.server import MAX_EVENTS_KEPT

pytestmark = pytest.mark.network

#: arm/disarm pairs per datagram: 40 frames, under a source's 0.1 s burst of 100
_PAIRS_PER_DATAGRAM = 20
#: a datagram per socket this often, s (800 frames/s: under a source's budget of 1k/s)
_PACE_S = 0.05


def test_the_event_log_keeps_its_newest_entries_and_counts_the_rest() -> None:
    log = EventLog(3)
    for i in range(10):
        log.append(i)
    assert list(log) == [7, 8, 9] and log.dropped == 7
    assert log[-1] == 9 and len(log) + log.dropped == 10


def _session_ends(server) -> int:
    stops = server.stats.stops
    return len(stops) + getattr(stops, "dropped", 0)


def test_an_arm_disarm_flood_leaves_the_rig_s_logs_bounded_and_its_owner_served() -> None:
    """Four unsigned sockets arm and disarm an idle lockstep rig over loopback until it
    has ended MAX_EVENTS_KEPT + 300 sessions (each datagram 20 arm/disarm pairs, paced
    under the per-source budgets, so nearly every pair is a session): its stops and
    session openings stay at MAX_EVENTS_KEPT each, the rest counted as dropped, and a host
    then runs the paper scenario to the end on it."""
    target = MAX_EVENTS_KEPT + 300
    with serve_in_thread("paper", lockstep=True) as server:
        port = server.address[1]
        flood = [client(port, sysid=200 + i) for i in range(4)]
        try:
            burst = [c.pack([m for _ in range(_PAIRS_PER_DATAGRAM) for m in (
                c.mav.command_long_encode(1, 1, 400, 0, 1.0, NONCE + 1, 0, 0, 0, 0, 0),
                c.mav.command_long_encode(1, 1, 400, 0, 0.0, NONCE + 1, 0, 0, 0, 0, 0))])
                for c in flood]
            t_end = time.monotonic() + 120.0   # generous: the machine is shared
            while _session_ends(server) < target and time.monotonic() < t_end:
                for c, data in zip(flood, burst, strict=True):
                    c.send_raw(data)
                time.sleep(_PACE_S)
            assert _session_ends(server) >= target, _session_ends(server)
            time.sleep(0.2)   # the budgets refill: a last disarm from each is read
            for c in flood:
                c.send_raw(c.pack([c.mav.command_long_encode(1, 1, 400, 0, 0.0, NONCE + 1,
                                                             0, 0, 0, 0, 0)]))
            assert wait_until(lambda: server.session is None, 10.0)
        finally:
            for c in flood:
                c.close()
        run = paper_run(f"udpout:127.0.0.1:{port}", 0.5)
        assert wait_until(lambda: server.session is None, 10.0)
        report = server.report()
    assert not run.stopped_early, run.stop_reason
    stops, opened = report["stops"], report["armed_wall_s"]
    assert len(stops) == MAX_EVENTS_KEPT, len(stops)
    assert len(opened) == MAX_EVENTS_KEPT, len(opened)
    dropped = report["events_dropped"]
    assert dropped["stops"] >= target - MAX_EVENTS_KEPT
    # every session opened was ended (the owner's last), none lost from the count
    assert len(opened) + dropped["armed_wall_s"] == len(stops) + dropped["stops"]
    assert stops[-1]["cause"] == "disarm" and stops[-1]["wall_s"] >= opened[-1]
    assert report["steps"] >= 500   # the owner's whole run: 0.5 s at 1 kHz
