"""The served rig's watchdog runs on its own thread (twin.hal.watchdog): it trips at its
period even while the serving loop is stalled."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from _mavlink_support import NONCE, arm, client, controls_frame
from _support import wait_until

from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.link import mavlink2
from twin.hal.watchdog import CommandWatchdog


def test_the_watchdog_thread_trips_one_period_before_the_limit_once_per_command() -> None:
    trips: list[float] = []
    wd = CommandWatchdog(0.05, 0.001, trips.append)
    wd.start()
    try:
        t0 = time.perf_counter()
        wd.feed(t0)
        assert wait_until(lambda: bool(trips), 1.0)
        assert 0.049 <= trips[0] < 0.049 + 0.05, trips   # due at 49 ms; woken late at most
        trip = wd.take_trip()
        assert trip is not None and wd.take_trip() is None
        time.sleep(0.1)
        assert len(trips) == 1                            # latched: no second trip
        wd.feed(time.perf_counter())
        wd.disarm()                                        # disarmed: nothing to watch
        time.sleep(0.1)
        assert len(trips) == 1
    finally:
        wd.stop()


def test_rt_priority_is_applied_or_the_refusal_is_said() -> None:
    wd = CommandWatchdog(0.05, 0.001, lambda age: None, rt_priority=10)
    wd.start()
    try:
        assert wait_until(lambda: wd.rt_status != "normal scheduler", 1.0)
        assert wd.rt_status == "SCHED_FIFO 10" or "refused" in wd.rt_status
    finally:
        wd.stop()


@pytest.mark.network
def test_the_rig_watchdog_trips_at_its_period_while_the_serving_loop_is_stalled() -> None:
    # the watchdog was checked by the serving loop, once per cycle: a loop starved of CPU
    # tripped late (227 ms under load, against 50 ms)
    with serve_in_thread("paper", lockstep=False) as server:
        owner = client(server.address[1])
        assert arm(owner)[0] == mavlink2.MAV_RESULT_ACCEPTED
        stall = threading.Event()
        step = server._step

        def stalled_step(volts: np.ndarray) -> None:
            if stall.is_set():
                stall.clear()
                time.sleep(0.3)   # the serving loop gets no CPU for 300 ms
            step(volts)

        server._step = stalled_step
        for _ in range(20):
            owner.send_raw(controls_frame(owner, (0.1, 0.0), flags=0, nonce=NONCE))
            owner.poll(0.002)
        stall.set()                 # the owner's last command, then the loop stalls
        assert wait_until(lambda: bool(server.stats.watchdog_trips), 2.0)
        age = server.stats.watchdog_trips[0]["command_age_s"]
        latched = server.watchdog_latched
    assert latched
    assert age < 0.1, age   # the stalled loop would have seen it only after 300 ms
