"""The served rig's watchdog runs on its own thread (twin.hal.watchdog): it trips at its
period even while the serving loop is stalled."""

from __future__ import annotations

import time

import numpy as np
import pytest
from _mavlink_support import NONCE, arm, client, controls_frame
from _support import wait_until

from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.link import mavlink2
from twin.hal.watchdog import CommandWatchdog


class _Clock:
    """A clock the test sets; it counts the watchdog thread's reads of it (each read is
    one look at the deadline), so that "no trip yet" is asserted after the thread looked,
    not after a sleep."""

    def __init__(self) -> None:
        self.now, self.reads = 0.0, 0

    def __call__(self) -> float:
        self.reads += 1
        return self.now

    def looked(self, times: int = 3) -> bool:
        """Wait until the thread read the clock ``times`` more times."""
        n = self.reads
        return wait_until(lambda: self.reads >= n + times, 30.0)


def test_the_watchdog_thread_trips_one_period_before_the_limit_once_per_command() -> None:
    # on a clock the test sets: the trip's moment is the rule's, not the scheduler's
    trips: list[float] = []
    clock = _Clock()
    wd = CommandWatchdog(0.05, 0.001, trips.append, clock=clock)
    wd.start()
    try:
        clock.now = 100.0
        wd.feed(100.0)
        clock.now = 100.0 + 0.049 - 1e-6      # just before the coming period would be stale
        assert clock.looked() and trips == [], trips
        clock.now = 100.0 + 0.049 + 1e-6
        assert wait_until(lambda: bool(trips), 30.0), "no trip 49 ms after the command"
        assert trips == [pytest.approx(0.049 + 1e-6, abs=1e-9)], trips
        trip = wd.take_trip()
        assert trip is not None and wd.take_trip() is None
        clock.now += 1.0
        time.sleep(0.1)   # latched: no second trip (a sleep: only a false pass can come of it)
        assert len(trips) == 1, trips
        wd.feed(clock.now)
        wd.disarm()                                        # disarmed: nothing to watch
        clock.now += 1.0
        time.sleep(0.1)
        assert len(trips) == 1, trips
        wd.feed(clock.now)                                 # armed again: the next command
        clock.now += 0.049 + 1e-6
        assert wait_until(lambda: len(trips) == 2, 30.0), trips
        assert trips[1] == pytest.approx(0.049 + 1e-6, abs=1e-9), trips
    finally:
        wd.stop()


def test_rt_priority_is_applied_or_the_refusal_is_said() -> None:
    wd = CommandWatchdog(0.05, 0.001, lambda age: None, rt_priority=10)
    wd.start()
    try:
        assert wait_until(lambda: wd.rt_status != "normal scheduler", 30.0)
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
        seen_in_stall: list[bool] = []
        step = server._step

        def stalled_step(volts: np.ndarray) -> None:
            # the first period after the owner's command: the serving loop gets no CPU
            # until the watchdog latches (or 30 s): a watchdog checked by the loop cannot
            # latch meanwhile, the watchdog thread must
            if server.last_command_wall is not None and not seen_in_stall:
                seen_in_stall.append(wait_until(lambda: server.watchdog_latched, 30.0))
            step(volts)

        server._step = stalled_step
        # one command (a test thread starved between several would trip it before the stall)
        owner.send_raw(controls_frame(owner, (0.1, 0.0), flags=0, nonce=NONCE))
        assert wait_until(lambda: bool(seen_in_stall), 60.0), "no period ran after the command"
        assert wait_until(lambda: bool(server.stats.watchdog_trips), 60.0), seen_in_stall
        trips = list(server.stats.watchdog_trips)
        latched = server.watchdog_latched
    assert latched
    assert seen_in_stall == [True], f"the watchdog did not latch while the loop stalled: {trips}"


def test_a_tripped_watchdog_thread_sleeps_until_the_next_command() -> None:
    """After its trip the thread has no command to watch and sleeps (planted bug: the trip
    kept the command, and the thread looked at the clock in a busy loop, a core at 100 %
    for as long as the rig stayed latched; every other test passed)."""
    trips: list[float] = []
    clock = _Clock()
    wd = CommandWatchdog(0.05, 0.001, trips.append, clock=clock)
    wd.start()
    try:
        clock.now = 10.0
        wd.feed(10.0)
        clock.now = 10.1
        assert wait_until(lambda: bool(trips), 30.0)
        n, t0 = clock.reads, time.monotonic()
        time.sleep(0.2)
        looks = (clock.reads - n) / (time.monotonic() - t0)
        # asleep: no look at all (nothing to watch); awake, it would look every 2 ms
        assert looks < 100.0, f"the latched watchdog looked at the clock {looks:.0f} times a s"
        assert len(trips) == 1
    finally:
        wd.stop()
