"""The served twin under abuse: garbage, arming discipline, and a link cut mid-run."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from _support import wait_until

from controllers import make_controller, make_reference
from controllers.base import ControlOutput
from twin.hal import LinkLost, SafeRig
from twin.hal.loopback import UdpRelay, serve_in_thread
from twin.hal.mavlink import MavlinkRig
from twin.hal.mavlink_link import MavConnection, mavlink2
from twin.hal.mavlink_profile import FLAG_EXACT_VOLTS, step_to_usec
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network

ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def _client(port: int, sysid: int = 255) -> MavConnection:
    return MavConnection(f"udpout:127.0.0.1:{port}", system_id=sysid, component_id=190)


def _arm(c: MavConnection, value: float = 1.0) -> int:
    c.send(c.mav.command_long_encode(1, 1, 400, 0, value, 0, 0, 0, 0, 0, 0))
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        for m, _ in c.poll(0.05):
            if m.get_type() == "COMMAND_ACK" and m.command == 400 \
                    and m.target_system == c.mav.srcSystem:
                return int(m.result)
    raise AssertionError("no COMMAND_ACK")


def _controls(c: MavConnection, volts_norm, step: int = 0, mode: int = ARMED,
              flags: int = LOCKSTEP, extra=()):
    ctl = [0.0] * 16
    ctl[:2] = list(volts_norm)
    for i, v in extra:
        ctl[i] = v
    c.send(c.mav.hil_actuator_controls_encode(step_to_usec(step, 1e-3), ctl, mode, flags))


class _Constant:
    """Holds 2 V on both motors: the link test needs live outputs, not good tracking."""

    name = "constant"

    def reset(self) -> None: ...
    def describe(self) -> dict[str, object]: return {"u_d": [2.0, 2.0]}

    def compute(self, t: float, x: np.ndarray, ref: object) -> ControlOutput:
        return ControlOutput(u_d=np.array([2.0, 2.0]))


def _short_run(port: int, duration: float = 0.3, controller: str = "annibocc"):
    plant = load_params("paper")
    ctl = (_Constant() if controller == "constant" else
           make_controller(controller, plant.model(), plant.control_period,
                           rng=np.random.default_rng(0)))
    rig = SafeRig(MavlinkRig(f"udpout:127.0.0.1:{port}", plant, state_timeout=0.3))
    return run_closed_loop(ctl, rig, make_reference("paper"), duration), rig


def test_commands_before_arm_move_nothing() -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        c = _client(server.address[1])
        c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
        x0 = server.twin.state
        for k in range(20):
            _controls(c, [1.0, -1.0], step=k)
        assert wait_until(lambda: server.stats.ignored.get("actuators while disarmed", 0) == 20)
        assert server.twin.steps == 0 and np.array_equal(server.twin.state, x0)
        assert np.all(server.applied == 0)
        c.close()
    with serve_in_thread("paper", lockstep=False) as server:  # real time: gravity only
        c = _client(server.address[1])
        for _ in range(20):
            _controls(c, [1.0, -1.0], flags=0)
            time.sleep(0.002)
        assert wait_until(lambda: server.stats.ignored.get("actuators while disarmed", 0) == 20)
        assert np.all(server.applied == 0) and np.all(server.twin.tau == 0)
        assert not server.armed
        c.close()


def test_garbage_is_ignored_or_clamped_and_the_rig_keeps_serving() -> None:
    rng = np.random.default_rng(5)
    with serve_in_thread("paper", lockstep=True) as server:
        port = server.address[1]
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(200):  # random bytes, some starting with a MAVLink 2 magic
            blob = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            raw.sendto(b"\xfd" + blob if rng.random() < 0.5 else blob, ("127.0.0.1", port))
        good = _client(port)
        hb = good.mav.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(good.mav)
        arm = good.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(good.mav)
        for frame in (hb, arm):
            for cut in (1, 5, 11, len(frame) - 1):  # truncated frames
                raw.sendto(frame[:cut], ("127.0.0.1", port))
        # a bit flipped in the payload: CRC failure
        raw.sendto(arm[:12] + bytes([arm[12] ^ 0xFF]) + arm[13:], ("127.0.0.1", port))
        assert wait_until(lambda: server.conn.stats.bad_data > 0)
        assert not server.armed
        # wrong system ids: an arm aimed at system 7, and a stranger's actuators
        stranger = _client(port, sysid=42)
        stranger.send(stranger.mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert wait_until(lambda: server.stats.ignored.get("command for another system") == 1)
        assert not server.armed
        assert _arm(good) == mavlink2.MAV_RESULT_ACCEPTED
        assert _arm(stranger) == mavlink2.MAV_RESULT_DENIED
        _controls(stranger, [1.0, 1.0], step=0)
        assert wait_until(lambda: server.stats.ignored.get("actuators from a non-owner") == 1)
        assert server.twin.steps == 0
        # out-of-range and non-finite controls from the owner
        _controls(good, [float("nan"), 0.0], step=0)
        assert wait_until(lambda: server.stats.ignored.get("non-finite controls") == 1)
        assert server.twin.steps == 0
        _controls(good, [50.0, -50.0], step=0)  # clamped to full scale (+-256 V unlimited)
        assert wait_until(lambda: server.twin.steps == 1)
        np.testing.assert_array_equal(server.applied, [256.0, -256.0])
        assert server.stats.clamped == 1
        # exact-volts supplement that disagrees with controls[0..1]: ignored, not obeyed
        _controls(good, [0.0, 0.0], step=1, flags=LOCKSTEP | FLAG_EXACT_VOLTS,
                  extra=[(2, 100.0), (3, 100.0)])
        assert wait_until(lambda: server.twin.steps == 2)
        np.testing.assert_array_equal(server.applied, [0.0, 0.0])
        assert server.stats.ignored.get("inconsistent exact volts") == 1
        # a stale step index does not step; unknown messages are counted
        _controls(good, [0.1, 0.1], step=99)
        good.send(good.mav.param_request_list_encode(1, 1))
        assert wait_until(lambda: server.stats.ignored.get("stale step index") == 1
                     and server.stats.ignored.get("unhandled PARAM_REQUEST_LIST") == 1)
        assert server.twin.steps == 2
        assert _arm(good, 0.0) == mavlink2.MAV_RESULT_ACCEPTED
        for c in (good, stranger):
            c.close()
        raw.close()
        # still serving: a real host runs a closed loop afterwards
        result, _ = _short_run(port)
        assert not result.stopped_early, result.stop_reason


def test_link_cut_mid_run_zeroes_within_50ms_and_the_host_stops_safely(
        record_property) -> None:
    with serve_in_thread("paper", lockstep=False) as server:
        relay = UdpRelay(server.address)
        timer = threading.Timer(0.5, relay.cut)
        timer.start()
        try:
            t0 = time.monotonic()
            result, rig = _short_run(relay.port, duration=5.0, controller="constant")
            elapsed = time.monotonic() - t0
        finally:
            timer.cancel()
            relay.close()
        assert result.stopped_early and isinstance(result.error, LinkLost), result.stop_reason
        assert elapsed < 2.0  # loss reported ~state_timeout after the cut, not at the end
        assert 10 < result.steps < 700  # the host may run well below 1 kHz on a busy box
        assert not rig.armed and np.all(rig.last_sent == 0)
        assert wait_until(lambda: len(server.stats.watchdog_trips) == 1, 1.0)
        age = server.stats.watchdog_trips[0]["command_age_s"]
        record_property("rig_watchdog_command_age_s", age)
        assert age <= 0.050 + 0.002  # zeroed before the 50 ms limit (+ scheduling slop)
        assert server.watchdog_latched and np.all(server.applied == 0)
        assert not server.outputs_live
