"""The served twin under abuse: garbage, arming discipline, and a link cut mid-run."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest
from _mavlink_support import FLAG_EXACT, arm, client, controls_frame, paper_run
from _support import wait_until

from controllers import make_reference
from controllers.base import ControlOutput
from twin.hal import LinkLost, SafeRig
from twin.hal.loopback import UdpRelay, serve_in_process, serve_in_thread
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import mavlink2
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network


class _Constant:
    """Holds 2 V on both motors: the link test needs live outputs, not good tracking."""

    name = "constant"

    def reset(self) -> None: ...
    def describe(self) -> dict[str, object]: return {"u_d": [2.0, 2.0]}

    def compute(self, t: float, x: np.ndarray, ref: object) -> ControlOutput:
        return ControlOutput(u_d=np.array([2.0, 2.0]))


def test_commands_before_arm_move_nothing() -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        c = client(server.address[1])
        c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
        x0 = server.twin.state
        for k in range(20):
            c.send_raw(controls_frame(c, [1.0, -1.0], step=k))
        assert wait_until(lambda: server.stats.ignored.get("actuators while disarmed", 0) == 20)
        assert server.twin.steps == 0 and np.array_equal(server.twin.state, x0)
        assert np.all(server.applied == 0)
        c.close()
    with serve_in_thread("paper", lockstep=False) as server:  # real time: gravity only
        c = client(server.address[1])
        for _ in range(20):
            c.send_raw(controls_frame(c, [1.0, -1.0], flags=0))
            time.sleep(0.002)
        assert wait_until(lambda: server.stats.ignored.get("actuators while disarmed", 0) == 20)
        assert np.all(server.applied == 0) and np.all(server.twin.tau == 0)
        assert not server.armed
        c.close()


def test_garbage_is_ignored_or_clamped_and_the_rig_keeps_serving() -> None:
    rng = np.random.default_rng(5)
    with serve_in_thread("paper", lockstep=True) as server:
        port = server.address[1]
        dest = ("127.0.0.1", port)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(200):  # random bytes, some starting with a MAVLink 2 magic
            blob = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            raw.sendto(b"\xfd" + blob if rng.random() < 0.5 else blob, dest)
        good = client(port)
        hb = good.pack([good.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)])
        arm_cmd = good.pack([good.mav.command_long_encode(1, 1, 400, 0, 1, 7, 0, 0, 0, 0, 0)])
        for frame in (hb, arm_cmd):
            for cut in (1, 5, 11, len(frame) - 1):  # truncated frames
                raw.sendto(frame[:cut], dest)
        # a bit flipped in the payload: CRC failure
        raw.sendto(arm_cmd[:12] + bytes([arm_cmd[12] ^ 0xFF]) + arm_cmd[13:], dest)
        assert wait_until(lambda: server.conn.stats.bad_data > 0)
        assert not server.armed
        # wrong system ids: an arm aimed at system 7, and an arm without a session nonce
        stranger = client(port, sysid=42)
        stranger.send(stranger.mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert wait_until(lambda: server.stats.ignored.get("command for another system") == 1)
        assert arm(good, nonce=0)[0] == mavlink2.MAV_RESULT_DENIED
        assert not server.armed
        assert arm(good)[0] == mavlink2.MAV_RESULT_ACCEPTED
        # the owner's controls with another session's nonce do nothing
        good.send_raw(controls_frame(good, [1.0, 1.0], step=0, nonce=99))
        assert wait_until(lambda: server.stats.ignored.get(
            "actuators with another session's nonce") == 1)
        # non-finite and out-of-range controls from the owner end the session, zeroed
        # (tests/test_safety_wire.py holds every axis and sign); the owner arms again
        good.send_raw(controls_frame(good, [float("nan"), 0.0], step=0))
        assert wait_until(lambda: server.stats.ignored.get("non-finite controls") == 1)
        assert wait_until(lambda: not server.armed) and server.stop_cause == "bad-command"
        assert arm(good)[0] == mavlink2.MAV_RESULT_ACCEPTED
        good.send_raw(controls_frame(good, [50.0, -50.0], step=0))
        assert wait_until(lambda: server.stats.ignored.get("controls beyond full scale") == 1)
        assert wait_until(lambda: not server.armed) and np.all(server.applied == 0)
        assert server.twin.steps == 0
        assert arm(good)[0] == mavlink2.MAV_RESULT_ACCEPTED
        good.send_raw(controls_frame(good, [1.0, -1.0], step=0))      # full scale: 256 V
        assert wait_until(lambda: server.twin.steps == 1)
        np.testing.assert_array_equal(server.applied, [256.0, -256.0])
        # an exact-volts supplement just past full scale is clamped like the standard field
        lo = 256.000244140625 - 256.0
        good.send_raw(controls_frame(good, [1.0, -1.0], step=1, flags=FLAG_EXACT,
                                     extra=[(2, 256.0), (3, -256.0), (4, lo), (5, -lo)]))
        assert wait_until(lambda: server.twin.steps == 2)
        np.testing.assert_array_equal(server.applied, [256.0, -256.0])
        assert server.stats.clamped == 1
        # an exact-volts supplement that disagrees with controls[0..1]: ignored, not obeyed
        good.send_raw(controls_frame(good, [0.0, 0.0], step=2, flags=FLAG_EXACT,
                                     extra=[(2, 100.0), (3, 100.0)]))
        assert wait_until(lambda: server.twin.steps == 3)
        np.testing.assert_array_equal(server.applied, [0.0, 0.0])
        assert server.stats.ignored.get("inconsistent exact volts") == 1
        # a stale step number does not step; unknown messages are counted
        good.send_raw(controls_frame(good, [0.1, 0.1], step=99))
        good.send(good.mav.mission_count_encode(1, 1, 0, 0))
        assert wait_until(lambda: server.stats.ignored.get("stale step number") == 1
                          and server.stats.ignored.get("unhandled message") == 1)
        assert server.twin.steps == 3
        assert arm(good, 0.0)[0] == mavlink2.MAV_RESULT_ACCEPTED
        for c in (good, stranger):
            c.close()
        raw.close()
        # still serving: a real host runs a closed loop afterwards
        result = paper_run(f"udpout:127.0.0.1:{port}", 0.3)
        assert not result.stopped_early, result.stop_reason


def test_per_peer_tables_are_bounded() -> None:
    """Many sources (each with a valid unsigned frame) cannot grow the rig's tables."""
    with serve_in_thread("paper", lockstep=True) as server:
        port = server.address[1]
        c = client(port)
        hb = c.pack([c.mav.heartbeat_encode(6, 8, 0, 0, 4, 3)])
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(300)]
        for s in socks:
            s.sendto(hb, ("127.0.0.1", port))
        assert wait_until(lambda: server.conn.stats.rx_packets >= 250)
        assert len(server._peers) <= 8 and len(server.conn._budgets) <= 256
        for s in socks:
            s.close()
        c.close()


def test_link_cut_mid_run_zeroes_the_motors_and_the_host_stops_safely(tmp_path) -> None:
    """The rig runs in its own process: the host's GC or GIL cannot stall its watchdog."""
    stats = tmp_path / "stats.json"
    plant = load_params("paper")
    # 1 s: a host stalled by a loaded machine must not trip it before the cut
    with serve_in_process("--stats", str(stats), "--watchdog-ms", "1000") as rig_proc:
        relay = UdpRelay(("127.0.0.1", rig_proc.port))
        timer = threading.Timer(1.0, relay.cut)
        try:
            rig = SafeRig(MavlinkRig(relay.uri, plant, state_timeout=0.3))
            timer.start()
            t0 = time.monotonic()
            result = run_closed_loop(_Constant(), rig, make_reference("paper"), 60.0)
            elapsed = time.monotonic() - t0
        finally:
            timer.cancel()
            relay.close()
    err = rig_proc.stderr_tail
    assert result.stopped_early and isinstance(result.error, LinkLost), (result.stop_reason,
                                                                         err)
    assert "no state sample" in result.stop_reason or "HEARTBEAT" in result.stop_reason
    # the loss is reported ~state_timeout after the cut at 1 s, not at the end of the 60 s
    # run (a generous bound: how soon is a timing)
    assert elapsed < 30.0, (elapsed, result.steps, result.stop_reason)
    assert 10 < result.steps < 30_000, (result.steps, result.stop_reason)
    assert not rig.armed and np.all(rig.last_sent == 0)
    report = json.loads(stats.read_text())
    assert len(report["watchdog_trips"]) == 1, (report["watchdog_trips"], err)
    # zeroed by the rule of the 1 s limit, never early; how late a loaded machine wakes the
    # watchdog is a timing, not asserted here (tools/mavlink_check.py watchdog measures the
    # 50 ms figure)
    trip = report["watchdog_trips"][0]
    assert trip["due_age_s"] == pytest.approx(1.0 - plant.control_period, abs=1e-9), trip
    assert trip["command_age_s"] >= trip["due_age_s"] - 1e-9, trip
