"""MAVLink 2 signing end to end: every message type the rig acts on is refused unsigned,
wrongly keyed, replayed or from a spoofed owner (the twin does not step), frames are
dropped before any peer is registered, and a restarted rig cannot be replayed into."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _mavlink_support import NONCE, arm_frame, client, controls_frame, paper_run
from _support import wait_until

from twin.hal import LinkLost, open_rig
from twin.hal.loopback import serve_in_thread
from twin.plant.params import load_params

pytestmark = pytest.mark.network

KEY = bytes(range(1, 33))
WRONG = bytes(32 * [0xAA])


@pytest.fixture()
def key_file(tmp_path):
    f = tmp_path / "rig.key"
    f.write_text(KEY.hex() + "\n")
    f.chmod(0o600)
    return f


def _heartbeat_frame(c, armed_mode: int = 0) -> bytes:
    return c.pack([c.mav.heartbeat_encode(6, 8, armed_mode, 0, 4, 3)])


FRAMES = {
    "HEARTBEAT": _heartbeat_frame,
    "COMMAND_LONG": lambda c: arm_frame(c),
    "HIL_ACTUATOR_CONTROLS": lambda c: controls_frame(c, (0.5, 0.5), step=1),
}


@pytest.mark.parametrize("kind", sorted(FRAMES))
def test_unsigned_wrong_key_replayed_and_spoofed_frames_do_not_step_the_twin(kind) -> None:
    with serve_in_thread("paper", lockstep=True, signing_key=KEY) as server:
        port = server.address[1]
        dest = ("127.0.0.1", port)
        owner = client(port, key=KEY)
        owner.send_raw(arm_frame(owner))
        assert wait_until(lambda: server.armed)
        owner.send_raw(controls_frame(owner, (0.1, 0.1), step=0))
        assert wait_until(lambda: server.twin.steps == 1)
        x1, heartbeat_seen = server.twin.state, server._owner_heartbeat
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        unsigned = client(port)                    # the owner's ids, no key
        wrong = client(port, key=WRONG)            # the owner's ids and link, wrong key
        captured = FRAMES[kind](owner)             # genuine, but never sent: ...
        owner.send_raw(_heartbeat_frame(owner))    # ... a later genuine frame supersedes it
        before = server.conn.stats.rejected_signature
        for frame in (FRAMES[kind](unsigned), FRAMES[kind](wrong), captured):
            raw.sendto(frame, dest)                # from another socket: a spoofed owner
        owner.send_raw(captured)                   # a replay from the owner's own socket
        assert wait_until(lambda: server.conn.stats.rejected_signature == before + 4)
        assert server.twin.steps == 1 and np.array_equal(server.twin.state, x1)
        assert server.session is not None and server.session.nonce == NONCE
        assert server.stats.answered_from_cache == 0
        assert raw.getsockname() not in server._peers
        if kind == "HEARTBEAT":
            assert server._owner_heartbeat >= heartbeat_seen
        for c in (owner, unsigned, wrong):
            c.close()
        raw.close()


def test_unknown_message_ids_are_dropped_before_the_sender_is_registered() -> None:
    """Frames of an id outside the dialect used to bypass the signature check."""
    with serve_in_thread("paper", lockstep=True, signing_key=KEY) as server:
        port = server.address[1]
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c = client(port)
        frame = bytearray(_heartbeat_frame(c))
        for msgid in (9999, 12345, 60000, 77777):
            frame[7:10] = msgid.to_bytes(3, "little")
            raw.sendto(bytes(frame), ("127.0.0.1", port))
        assert wait_until(lambda: server.conn.stats.rejected_signature == 4)
        assert server.conn.stats.unknown_id == 0 and len(server._peers) == 0
        assert len(server.conn.stats.by_type) == 0
        c.close()
        raw.close()


def test_signed_run_completes_and_a_restarted_rig_refuses_the_captured_arm(
        key_file, tmp_path) -> None:
    state = tmp_path / "rig.key.link1.json"
    with serve_in_thread("paper", lockstep=True, signing_key=KEY,
                         signing_state_file=state) as server:
        port = server.address[1]
        result = paper_run(f"udpout:127.0.0.1:{port}?signing_key_file={key_file}", 0.2)
        assert not result.stopped_early, result.stop_reason
        assert server.stats.steps == 200
        genuine = client(port, key=KEY, sysid=254)
        captured = arm_frame(genuine)      # sent and captured by an attacker
        genuine.send_raw(captured)
        assert wait_until(lambda: server.armed)
        genuine.send_raw(arm_frame(genuine, 0.0))
        assert wait_until(lambda: not server.armed)
        genuine.close()
    assert state.exists()
    with serve_in_thread("paper", lockstep=True, signing_key=KEY,
                         signing_state_file=state) as server:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(captured, server.address)
        assert wait_until(lambda: server.conn.stats.rejected_signature >= 1)
        assert not server.armed and server.twin.steps == 0
        raw.close()
        # the genuine host, restarted too, still gets through (its timestamps persisted)
        result = paper_run(f"udpout:127.0.0.1:{server.address[1]}"
                           f"?signing_key_file={key_file}", 0.1)
        assert not result.stopped_early, result.stop_reason
    assert (tmp_path / "rig.key.link2.json").exists()


def test_host_rejects_an_unsigned_or_wrongly_keyed_rig(key_file) -> None:
    plant = load_params("paper")
    for rig_key in (None, WRONG):
        with serve_in_thread("paper", lockstep=True, signing_key=rig_key) as server:
            rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params=plant,
                           signing_key_file=key_file)
            rig.rig.connect_timeout = 1.0
            with pytest.raises(LinkLost, match="no HEARTBEAT"):
                rig.open()  # the rig's HEARTBEATs fail the host's signature check
            assert not server.armed


def test_a_flood_of_unsigned_frames_does_not_stop_a_signed_run(key_file) -> None:
    """Another process floods the rig with unsigned arms and controls while a signed host
    runs: the flood is dropped at the signature check and the run equals sim:."""
    sim = paper_run("sim:", 0.3)
    with serve_in_thread("paper", lockstep=True, signing_key=KEY) as server:
        port = server.address[1]
        c = client(port)
        junk = [arm_frame(c), controls_frame(c, (1.0, 1.0), step=0), _heartbeat_frame(c)]
        c.close()
        flood = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
            import socket, time
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            junk = {junk!r}
            t_end = time.monotonic() + 30
            k = 0
            while time.monotonic() < t_end:
                s.sendto(junk[k % 3], ("127.0.0.1", {port}))
                k += 1
            """)])
        try:
            assert wait_until(lambda: server.conn.stats.rejected_signature > 100)
            result = paper_run(f"udpout:127.0.0.1:{port}?signing_key_file={key_file}", 0.3)
        finally:
            flood.kill()
            flood.wait()
        assert not result.stopped_early, result.stop_reason
        n = result.log.n
        assert np.array_equal(result.log.state_true[:n], sim.log.state_true[:n])
