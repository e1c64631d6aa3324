"""MAVLink 2 signing end to end: both sides reject unsigned, wrongly signed and replayed
packets, and a forged future-timestamp packet does not lock out the genuine host."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from _support import wait_until

from controllers import make_controller, make_reference
from twin.hal import LinkLost, open_rig
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink_link import MavConnection, signing_timestamp_now
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network

KEY = bytes(range(1, 33))
WRONG = bytes(32 * [0xAA])


@pytest.fixture()
def key_file(tmp_path):
    f = tmp_path / "rig.key"
    f.write_text(KEY.hex() + "\n")
    f.chmod(0o600)
    return f


def _arm_frame(c: MavConnection, value: float = 1.0) -> bytes:
    """Pack (and, if keyed, sign) an arm command without sending it."""
    s = c.mav.signing
    if s.secret_key is not None:
        s.timestamp = max(s.timestamp, signing_timestamp_now())
    return bytes(c.mav.command_long_encode(1, 1, 400, 0, value, 0, 0, 0, 0, 0, 0).pack(c.mav))


def _run(uri: str, duration: float = 0.2):
    plant = load_params("paper")
    ctl = make_controller("annibocc", plant.model(), plant.control_period,
                          rng=np.random.default_rng(0))
    return run_closed_loop(ctl, open_rig(uri, params=plant), make_reference("paper"), duration)


def test_signed_lockstep_run_and_rejections(key_file) -> None:
    with serve_in_thread("paper", lockstep=True, signing_key=KEY) as server:
        port = server.address[1]
        dest = ("127.0.0.1", port)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        unsigned = MavConnection(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190)
        wrong = MavConnection(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190,
                              signing_key=WRONG, link_id=2)
        genuine = MavConnection(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190,
                                signing_key=KEY, link_id=2)
        raw.sendto(_arm_frame(unsigned), dest)
        raw.sendto(_arm_frame(wrong), dest)
        assert wait_until(lambda: server.conn.stats.rejected_signature == 2)
        assert not server.armed
        # a genuine, signed arm is accepted; the same bytes replayed later are not
        frame = _arm_frame(genuine)
        raw.sendto(frame, dest)
        assert wait_until(lambda: server.armed)
        raw.sendto(_arm_frame(genuine, 0.0), dest)
        assert wait_until(lambda: not server.armed)
        raw.sendto(frame, dest)  # replay of the arm
        assert wait_until(lambda: server.conn.stats.rejected_signature == 3)
        assert not server.armed
        # forged packet, same stream (link 2, system 255/190), timestamp a year ahead
        forger = MavConnection(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190,
                               signing_key=WRONG, link_id=2)
        forger.mav.signing.timestamp = signing_timestamp_now() + 365 * 86400 * 100_000
        raw.sendto(bytes(forger.mav.command_long_encode(
            1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(forger.mav)), dest)
        assert wait_until(lambda: server.conn.stats.rejected_signature == 4)
        # the genuine host (same stream) still gets through and runs signed
        result = _run(f"udpout:127.0.0.1:{port}?signing_key_file={key_file}")
        assert not result.stopped_early, result.stop_reason
        assert server.stats.steps == 200
        for c in (unsigned, wrong, genuine, forger):
            c.close()
        raw.close()


def test_host_rejects_an_unsigned_or_wrongly_keyed_rig(key_file) -> None:
    plant = load_params("paper")
    for rig_key in (None, WRONG):
        with serve_in_thread("paper", lockstep=True, signing_key=rig_key) as server:
            rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params=plant,
                           signing_key_file=key_file)
            rig.rig.connect_timeout = 1.5
            with pytest.raises(LinkLost):
                rig.open()  # the rig's HEARTBEATs fail the host's signature check
            assert not server.armed


def test_host_rejects_replayed_rig_packets(key_file) -> None:
    """A signed rig frame replayed to the host's connection is dropped."""
    rig_side = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                             signing_key=KEY, link_id=1)
    port = rig_side.transport.sock.getsockname()[1]
    host = MavConnection(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190,
                         signing_key=KEY, link_id=2)
    host.send(host.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
    got = []
    assert wait_until(lambda: bool(got.extend(rig_side.poll(0.01)) or got))
    addr = got[0][1]
    frame = bytes(rig_side.mav.heartbeat_encode(4, 0, 0, 0, 3, 3).pack(rig_side.mav))
    raw = rig_side.transport.sock
    raw.sendto(frame, addr)
    raw.sendto(frame, addr)
    msgs: list = []
    assert wait_until(lambda: bool(msgs.extend(host.poll(0.01))) or host.stats.rejected_signature)
    time.sleep(0.05)
    msgs.extend(host.poll(0.0))
    assert [m.get_type() for m, _ in msgs] == ["HEARTBEAT"]
    assert host.stats.rejected_signature == 1
    host.close()
    rig_side.close()
