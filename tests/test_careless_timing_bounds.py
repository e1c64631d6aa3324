"""Timing options past the point where they mean anything are refused, naming the option
(before, ``rig --watchdog-ms 1e308`` served a rig whose watchdog never tripped, and
``simulate --link-timeout 1e308`` resent to a dead lockstep rig for ever)."""

from __future__ import annotations

import pytest
from _support import cli_error

from twin.cli.rig import MAX_WATCHDOG_MS
from twin.cli.simulate import MAX_LINK_TIMEOUT_S
from twin.hal.mavlink.profile import HEARTBEAT_LOSS_S, LOCKSTEP_OWNER_LOSS_S


def test_the_bounds_are_the_rigs_owner_loss_stops():
    assert MAX_WATCHDOG_MS == 1e3 * HEARTBEAT_LOSS_S
    assert MAX_LINK_TIMEOUT_S == LOCKSTEP_OWNER_LOSS_S


@pytest.mark.parametrize("value", ["1e308", "3500.001", "1e6", "inf", "nan"])
def test_rig_refuses_a_watchdog_that_never_trips(capsys, value):
    line = cli_error(["rig", "--listen", "udpin:127.0.0.1:0", "--watchdog-ms", value], capsys)
    assert "--watchdog-ms" in line and "internal error" not in line, line


@pytest.mark.parametrize("value", ["1e308", "10.5", "inf"])
def test_simulate_refuses_a_link_timeout_past_the_rigs_owner_loss(tmp_path, capsys, value):
    line = cli_error(["simulate", "--rig", "udpout:127.0.0.1:9", "--link-timeout", value,
                      "--no-rrd"], capsys)
    assert "--link-timeout" in line and "internal error" not in line, line


def test_the_bounds_themselves_are_taken():
    from twin.cli.rig import watchdog_ms
    from twin.cli.simulate import link_timeout

    assert watchdog_ms("3500") == 3500.0 and watchdog_ms("2000") == 2000.0
    assert link_timeout("10") == 10.0
