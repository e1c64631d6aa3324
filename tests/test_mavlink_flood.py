"""Floods: one budget per source, and, while the rig has an owner (the host its pinned rig),
one budget shared by every other source together, so that the owner keeps the link however
many sockets a flood uses."""

from __future__ import annotations

import json
import time

import pytest

from controllers import make_controller, make_reference
from twin.hal.loopback import flood_in_process, serve_in_process
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import OTHERS_LIMIT_FPS, RATE_LIMIT_FPS, SOURCE_LIMIT_FPS, MavConnection
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network


def test_others_share_one_budget_while_the_owner_keeps_its_own() -> None:
    # four sockets at 12.5k frames/s each stayed under the per-source budget of 30k and
    # together stopped an unsigned free-running run
    c = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1)
    try:
        owner = ("127.0.0.1", 5000)
        flood = [("127.0.0.1", 6000 + i) for i in range(8)]
        c.priority = owner
        admitted = {a: 0 for a in flood}
        owner_ok = 0
        t0 = time.monotonic()
        for _ in range(2000):        # a burst: far faster than any budget refills
            owner_ok += c._admit(owner)
            for a in flood:
                admitted[a] += c._admit(a)
        took = time.monotonic() - t0
        others = sum(admitted.values())
        assert owner_ok == 2000      # within the owner's own 0.1 s burst of 3000
        assert 0.1 * RATE_LIMIT_FPS >= 2000
        # the others' one shared burst (plus what refilled meanwhile), however many they are
        assert others <= 0.1 * OTHERS_LIMIT_FPS + OTHERS_LIMIT_FPS * took + 1, admitted
        assert all(n <= 0.1 * SOURCE_LIMIT_FPS + SOURCE_LIMIT_FPS * took + 1
                   for n in admitted.values())
        c.priority = None            # no owner: each source its own budget only
        assert c._admit(("127.0.0.1", 7000))
    finally:
        c.close()


def test_an_unsigned_free_running_run_completes_against_50k_frames_from_4_sockets(
        tmp_path, record_property) -> None:
    """Four sockets of another process flood an unsigned free-running rig (its own
    process) with 50k frames/s in all (measured here, not assumed), from the host's own
    default ids: the run completes, and every command the host sent reached the rig as the
    owner's.

    The flood comes in datagrams of 5 frames (10k datagrams/s) to keep the generator's and
    the rig's CPU small on a shared 2-core machine; the budgets count frames. What this
    test is about is the owner's priority, not whether a loaded machine holds 1 kHz: the
    rig's watchdog is widened to 2 s, the host waits up to 5 s for a sample and its
    missed samples are not judged (the 50 ms watchdog is tested in
    test_mavlink_robustness; ``tools/mavlink_check.py flood --realtime --unsigned
    --sockets 4`` measures this case at the defaults)."""
    plant = load_params("quanser-heli")
    stats = tmp_path / "stats.json"
    with serve_in_process("--params", "quanser-heli", "--watchdog-ms", "2000",
                          "--stats", str(stats)) as rig_proc:
        with flood_in_process(rig_proc.port, 50_000.0, sockets=4,
                              frames_per_datagram=5) as fl:
            rig = MavlinkRig(rig_proc.uri, plant, state_timeout=5.0)
            # before the arm there is no owner to protect: the flood may delay the
            # negotiation (docs/mavlink.md); a starved machine took over the 5 s default
            rig.connect_timeout = 60.0
            result = run_closed_loop(make_controller("pid", plant.model(),
                                                     plant.control_period),
                                     rig, make_reference("paper"), 3.0)
        rig_proc.finish()
    report = json.loads(stats.read_text())
    record_property("flood", json.dumps(fl.as_dict()))
    assert fl.sockets >= 4 and len(set(fl.ports)) == fl.sockets
    # the flood, far over the budget of the others (what the test needs; the 50k frames/s
    # asked for are not always achieved on a loaded machine: tools/mavlink_check.py flood)
    assert fl.frames_per_s >= 5 * OTHERS_LIMIT_FPS, fl.as_dict()
    assert not result.stopped_early, result.stop_reason
    assert not report["watchdog_trips"]
    # the owner kept priority: every command it sent was received and taken as its own
    assert rig.quality.commands >= 3000             # one per step (and a zero at the end)
    assert report["owner_commands"] == rig.quality.commands, report
    # and the flood did not: nearly all of it was dropped by the budgets, unread
    assert report["rate_limited"] >= 0.5 * fl.datagrams, (report, fl.as_dict())
    assert report["refused"].get("actuators from another host", 0) > 0
