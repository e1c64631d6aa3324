"""A served twin (``heli2dof rig`` in its own process) under hostile peers on real loopback
sockets: what an outsider on the rig's machine can do with plain sockets, and what the
owner's run must survive."""

from __future__ import annotations

import os
import socket
import tempfile
import time
from pathlib import Path

import pytest
from _mavlink_support import NONCE, arm, arm_frame, client, controls_frame, max_diff, paper_run
from _support import wait_until

from controllers import make_controller, make_reference
from twin.hal import open_rig
from twin.hal.loopback import UdpRelay, serve_in_process
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import ACTIVE_ARMED, ACTIVE_WATCHDOG
from twin.hal.mavlink.transports import MAX_SOURCES, TcpServer, parse_uri
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network


def _cpu_s(pid: int) -> float:
    """The user + system CPU time process ``pid`` used so far, s (Linux ``/proc``)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs Linux /proc")
def test_idle_tcp_connections_beyond_the_cap_neither_lock_hosts_out_nor_spin_the_rig() -> None:
    """MAX_SOURCES + 8 connections that never send a byte: the rig used to stop accepting
    at the cap, leaving its listening socket readable for ever (its loop then spun a core)
    and every further host refused. Now the least recently heard client that does not own
    the session makes room: a host still connects and runs."""
    with serve_in_process("--lockstep", listen="tcp:127.0.0.1:0") as rig:
        idle = []
        try:
            for _ in range(MAX_SOURCES + 8):
                idle.append(socket.create_connection(("127.0.0.1", rig.port), timeout=5.0))
            time.sleep(0.5)   # the rig accepts what it will
            c0, t0 = _cpu_s(rig.proc.pid), time.monotonic()
            time.sleep(1.0)
            share = (_cpu_s(rig.proc.pid) - c0) / (time.monotonic() - t0)
            run = paper_run(rig.uri, 0.2)
        finally:
            for s in idle:
                s.close()
        assert share < 0.3, f"the idle rig used {share:.0%} of a core"
        assert not run.stopped_early, run.stop_reason
        assert wait_until(lambda: rig.proc.poll() is None, 0.1)


def test_a_tcp_client_that_never_reads_costs_the_rig_no_wait_and_is_closed() -> None:
    """A client whose receive window stays shut (it asks for answers, never reads them)
    used to hold the rig's loop 0.5 s in a blocking send each time its buffers filled, long
    enough for the owner's 50 ms watchdog or its lockstep link timeout. Now a send never
    waits: what the socket does not take waits in the client's own bounded buffer, and the
    client is closed once more than MAX_PENDING_BYTES pile up; the other client is served."""
    server = TcpServer("tcpin:127.0.0.1:0", parse_uri("tcpin:127.0.0.1:0"))
    mute = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    mute.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
    try:
        mute.connect(server.local())
        good = socket.create_connection(server.local(), timeout=5.0)
        assert wait_until(lambda: (server.recv(), len(server.clients) == 2)[1], 5.0)
        mute_addr = mute.getsockname()
        chunk = bytes(range(256)) * 256   # 64 KiB
        worst, sent = 0.0, 0
        while mute_addr in server.clients and sent < 400:
            t0 = time.perf_counter()
            server.send(chunk, mute_addr)
            worst = max(worst, time.perf_counter() - t0)
            sent += 1
        assert worst < 0.05, f"a send waited {1e3 * worst:.0f} ms"
        assert mute_addr not in server.clients, "the client that never reads was kept"
        assert mute_addr in server.closed and server.evicted == 1
        server.send(b"still served", good.getsockname())
        assert good.recv(64) == b"still served"
        good.close()
    finally:
        mute.close()
        server.close()


def _samples(c, seconds: float, send=None) -> list:
    """The ACTUATOR_OUTPUT_STATUS messages ``c`` receives over ``seconds`` s, calling
    ``send()`` every 5 ms meanwhile (None: silence)."""
    out, t_end = [], time.monotonic() + seconds
    while time.monotonic() < t_end:
        if send is not None:
            send()
        out += [m for m, _ in c.poll(0.005) if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
    return out


def test_a_resent_arm_does_not_clear_the_rig_watchdogs_latch() -> None:
    """The rig watchdog latches the outputs at zero "until a re-arm"; an arm resent with
    the session's own nonce is an answer to a lost ACK ("harmless", docs/mavlink.md), not a
    re-arm: a late duplicate of the owner's arm used to clear the latch, and the owner's
    next commands reached the motors again. Now only a new session clears it."""
    with serve_in_process("--params", "quanser-aero") as rig:   # real time, 500 Hz
        c = client(rig.port)
        try:
            c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
            assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
            live = _samples(c, 0.1, lambda: c.send_raw(controls_frame(c, [0.1, 0.1], flags=0)))
            assert any(m.active & ACTIVE_ARMED and not m.active & ACTIVE_WATCHDOG
                       for m in live)
            quiet = _samples(c, 0.3)                      # the owner goes quiet: latched
            assert quiet and quiet[-1].active & ACTIVE_WATCHDOG, [m.active for m in quiet]
            assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED   # the same nonce again
            after = _samples(c, 0.2, lambda: c.send_raw(controls_frame(c, [0.5, 0.5],
                                                                          flags=0)))
        finally:
            c.close()
    assert after, "no sample after the resent arm"
    assert all(m.active & ACTIVE_WATCHDOG for m in after), [hex(m.active) for m in after]
    assert all(m.actuator[2] == 0.0 and m.actuator[3] == 0.0 for m in after), \
        max(abs(m.actuator[2]) for m in after)


def _framed(msgid: int, payload: bytes, sysid: int = 42, crc_extra: int | None = None) -> bytes:
    """A MAVLink 2 frame of ``payload`` with a valid CRC (of the dialect's CRC_EXTRA for
    ``msgid``, or ``crc_extra``), whatever its length: what a careful forger sends."""
    import struct

    from twin.hal.mavlink.codec import x25_crc

    extra = mavlink2.mavlink_map[msgid].crc_extra if crc_extra is None else crc_extra
    head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, sysid, 190,
                       msgid & 0xFFFF, msgid >> 16)
    return head + payload + struct.pack("<H", x25_crc(head[1:] + payload, extra))


def _battery(port: int, rng) -> list[tuple[int, bytes]]:
    """(socket index, datagram) of one round of hostile traffic at a rig on ``port``."""
    import struct

    import numpy as np

    stranger, twin_ids = client(port, sysid=42), client(port)   # another id; the owner's ids
    nan, inf = float("nan"), float("inf")
    out = [(0, bytes(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8)))
           for _ in range(20)]                                   # random bytes
    arm_bytes = arm_frame(stranger)
    out += [(1, arm_bytes[:cut]) for cut in (1, 9, 12, len(arm_bytes) - 1)]   # truncated
    hac = struct.pack("<QQ16fB", 0, 1, *([1.0] * 15 + [float(NONCE)]), 128)
    out += [(2, _framed(93, hac + bytes(255 - len(hac)))),      # valid CRC, too long
            (2, _framed(93, b"")),                              # valid CRC, no payload
            (2, _framed(76, bytes(255))),
            (3, _framed(4242, bytes(range(40)), crc_extra=7)),  # unknown message ids
            (3, _framed(0xFFFFFF, b"\x01", crc_extra=0))]
    for c, i in ((stranger, 4), (twin_ids, 5)):                  # a second host, armed or not
        out += [(i, arm_frame(c)), (i, arm_frame(c, 0.0)), (i, arm_frame(c, nonce=0))]
        out += [(i, controls_frame(c, [1.0, -1.0], step=k)) for k in range(3)]
        out += [(i, controls_frame(c, [v, 0.0])) for v in (nan, inf, -inf, 1e30)]
    out.append((6, arm_bytes * (65000 // len(arm_bytes))))      # one oversized datagram
    stranger.close()
    twin_ids.close()
    return out


def test_an_owners_lockstep_run_equals_sim_under_a_hostile_battery() -> None:
    """While a host runs the paper scenario on a served twin (its own process), another
    process's sockets send random bytes, truncated frames, frames with a valid CRC but a
    wrong length or an unknown id, arms, disarms, nonce-less arms and NaN/Inf/huge commands
    from a second system id and from the owner's own ids on other ports, an oversized
    datagram, and a flood over the per-source budget from 16 ports. The rig never crashes,
    never obeys any of it, counts what it dropped, and the owner's run is bit for bit
    sim:'s."""
    import json
    import threading

    import numpy as np

    sim = paper_run("sim:", 0.5)
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        with serve_in_process("--lockstep", "--stats", str(stats)) as rig:
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(16)]
            stop = threading.Event()
            rounds = [0]

            def attack() -> None:
                rng = np.random.default_rng(7)
                dest = ("127.0.0.1", rig.port)
                flooder = client(rig.port, sysid=43)
                flood = arm_frame(flooder) * 20   # 20 frames a datagram
                flooder.close()
                while not stop.is_set():
                    for i, data in _battery(rig.port, rng):
                        socks[i].sendto(data, dest)
                    for s in socks:                                      # 16 ports x 2000 frames
                        for _ in range(100):
                            s.sendto(flood, dest)
                    rounds[0] += 1
                    time.sleep(0.02)

            plant = load_params("paper")
            ctl = make_controller("annibocc", plant.model(), plant.control_period,
                                  rng=np.random.default_rng(0))
            owner = open_rig(rig.uri, params=plant)
            # from the owner's arm on (before it, a flood from many sockets may hold the
            # arm off: docs/mavlink.md, Threat model)
            t = threading.Thread(target=lambda: wait_until(lambda: owner.armed, 60.0)
                                 and attack(), daemon=True)
            t.start()
            try:
                run = run_closed_loop(ctl, owner, make_reference("paper"), 0.5)
            finally:
                stop.set()
                t.join(10.0)
                for s in socks:
                    s.close()
            rc, _, err = rig.finish()
        report = json.loads(stats.read_text())
    assert rc == 143 and "Traceback" not in err, err[-2000:]
    assert not run.stopped_early, run.stop_reason
    assert max_diff(sim, run)["true_state"] == 0.0
    assert rounds[0] >= 2
    assert report["bad_data"] > 0 and report["unknown_id"] > 0 and report["rate_limited"] > 0
    refused = report["refused"]
    assert refused.get("arm from another host", 0) > 0, report
    assert refused.get("actuators from another host", 0) > 0, report
    assert report["owner_commands"] >= run.log.n - 1, report
    # the owner's session ended on its own disarm, at the end of its run (once it was idle,
    # the flood's arms could open one of their own: anyone may arm an idle unsigned rig)
    first = report["stops"][0]
    assert first["cause"] == "disarm" and first["run_time_s"] == pytest.approx(0.5), first


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs Linux /proc")
def test_garbage_datagrams_cost_the_rig_little_and_a_host_is_answered_at_once() -> None:
    """Bytes that are no frame spend nothing of a frame budget, and resynchronising on
    '\\xfd\\xff' pairs searched the rest of the datagram for each kind of start byte at
    every byte: one 65 kB datagram cost the rig 141 ms of CPU (15 ms of '\\xfd' alone), so
    a few a second from one socket held the serving loop, owner or not. Now the search
    is one scan, and each resynchronisation spends the source's budget: the rest of the
    datagram is dropped once it is empty."""
    with serve_in_process("--lockstep") as rig:
        dest = ("127.0.0.1", rig.port)
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        host = client(rig.port)
        try:
            c0 = _cpu_s(rig.proc.pid)
            for blob in (b"\xfd\xff" * 32500, b"\xfd" * 65000) * 10:   # 1.3 MB in all
                raw.sendto(blob, dest)
            t0 = time.monotonic()
            host.send(host.mav.param_request_list_encode(1, 1))
            answered = wait_until(lambda: any(m.get_type() == "PARAM_VALUE"
                                              for m, _ in host.poll(0.01)), 30.0)
            took = time.monotonic() - t0
            cpu = _cpu_s(rig.proc.pid) - c0
        finally:
            raw.close()
            host.close()
        assert answered
        # before: answered after 1.0-1.4 s, the rig used 0.6-0.8 s of CPU; now 3-13 ms, 0 s
        assert took < 0.5 and cpu < 0.2, f"answered after {took:.2f} s; the rig used {cpu:.2f} s"


class _RecordingRelay(UdpRelay):
    """A :class:`UdpRelay` that keeps every datagram the host sent the rig (what an
    on-path listener captures), and can send them again from the host's own address."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.captured: list[bytes] = []
        super().__init__(target)

    def _forward(self, out, data, dest, f, now) -> None:
        if out is self.sock_rig:
            self.captured.append(bytes(data))
        super()._forward(out, data, dest, f, now)

    def replay(self) -> None:
        for data in self.captured:
            self.sock_rig.sendto(data, self.target)


def test_a_signed_rigs_captured_traffic_replayed_from_the_owners_address_moves_nothing(
        tmp_path) -> None:
    """A signed run through a relay that records it; then everything the host sent (its
    arm, every command, its disarm) is sent again from the address the rig knew as its
    owner, to the same rig and to the rig restarted on the same key: each frame is refused
    as a replay, nothing arms, and a genuine host runs on the restarted rig."""
    import json

    key = tmp_path / "rig.key"
    key.write_text(bytes(range(1, 33)).hex() + "\n")
    key.chmod(0o600)
    stats = tmp_path / "stats.json"
    for restart in (False, True):
        with serve_in_process("--lockstep", "--signing-key-file", str(key),
                              "--stats", str(stats)) as rig:
            with _RecordingRelay(("127.0.0.1", rig.port)) as relay:
                if not restart:
                    run = paper_run(f"{relay.uri}?signing_key_file={key}", 0.1)
                    assert not run.stopped_early, run.stop_reason
                    captured = list(relay.captured)
                relay.captured = captured
                relay.replay()
                host = client(rig.port)   # waits for the rig to have read the replay
                host.send(host.mav.param_request_list_encode(1, 1))
                time.sleep(0.3)
                host.close()
            rc, _, err = rig.finish()
        report = json.loads(stats.read_text())
        assert rc == 143 and "Traceback" not in err, err[-2000:]
        # each frame refused as a replay, or dropped unread over the source's budget
        dropped = report["rejected_signature"] + report["rate_limited"]
        assert report["rejected_signature"] > 0 and dropped >= len(captured), report
        sessions = len(report["armed_wall_s"])
        assert sessions == (0 if restart else 1), report["armed_wall_s"]
        assert report["steps"] == (0 if restart else 100), report["steps"]
    with serve_in_process("--lockstep", "--signing-key-file", str(key)) as rig:
        run = paper_run(f"udpout:127.0.0.1:{rig.port}?signing_key_file={key}", 0.1)
    assert not run.stopped_early, run.stop_reason


def test_a_fresh_real_time_rig_answers_a_host_from_its_first_period() -> None:
    """The twin's first step costs about 0.5 s (more under load); the rig took it in its
    first free-running cycle, after it had announced itself, so a host that armed at once
    waited that long for its ACK or its first sample (1.3 s and more beside a flood: a
    host's state timeout is 0.5 s). Now the rig steps its twin once before it serves."""
    with serve_in_process("--params", "quanser-aero") as rig:   # real time, 500 Hz
        t0 = time.monotonic()   # the rig has just said it serves
        c = client(rig.port)
        try:
            c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
            assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
            first = []
            while not first and time.monotonic() - t0 < 5.0:
                first = _samples(c, 0.01, lambda: c.send_raw(
                    controls_frame(c, [0.1, 0.1], flags=0)))
            took = time.monotonic() - t0
        finally:
            c.close()
    # before: 0.5-1.4 s (the first step's cost); now a few ms
    assert first and took < 0.35, f"the first sample came {took:.2f} s after the rig served"


def test_a_second_rig_or_listening_host_on_a_udp_port_in_use_is_refused(tmp_path) -> None:
    """The rig binds its port with SO_REUSEPORT (so that its owner gets a socket of its own
    beside it), which let a second ``heli2dof rig`` (or a ``simulate --rig udpin:``) of the
    same user bind the port in use without a word: the kernel then shared the hosts'
    datagrams between two twins at random. Now the port must be free first."""
    import subprocess
    import sys

    from twin.hal.loopback import HELI2DOF

    with serve_in_process("--lockstep") as rig:
        for args in (["rig", "--listen", f"udpin:127.0.0.1:{rig.port}", "--lockstep",
                      "--duration", "1"],
                     ["simulate", "--rig", f"udpin:127.0.0.1:{rig.port}", "--duration", "0.1",
                      "--no-rrd"]):
            r = subprocess.run([sys.executable, "-c", HELI2DOF, *args], capture_output=True,
                               text=True, timeout=60, cwd=tmp_path)
            assert r.returncode == 2, (args[0], r.returncode, r.stderr[-500:])
            assert "cannot bind: Address already in use" in r.stderr, r.stderr
        run = paper_run(rig.uri, 0.1)   # the first rig is untouched
    assert not run.stopped_early, run.stop_reason


def test_a_served_rig_that_goes_away_ends_no_rig_process_and_arms_are_refused() -> None:
    """``rig --plant URI`` serving a rig (here a MAVLink one) whose link is lost: the rig
    process used to end with 'error: no HEARTBEAT from a rig on ...' (exit 2) as it tried to
    reopen it, at the next arm (lockstep) or at once (real time), leaving every host without
    a rig. Now it keeps serving: an arm is refused (DENIED, 'plant down: ...') while the
    served rig cannot be reopened."""
    from twin.hal import RigError

    with serve_in_process("--lockstep") as inner:
        with serve_in_process("--lockstep", "--plant", inner.uri) as outer:
            first = paper_run(outer.uri, 0.1)
            assert not first.stopped_early, first.stop_reason
            inner.finish()
            try:
                second = paper_run(outer.uri, 0.1)
            except RigError as exc:
                refused = str(exc)
            else:
                refused = second.stop_reason
            time.sleep(0.5)
            alive = outer.proc.poll() is None
            rc, _, err = outer.finish()
    assert alive, err[-1500:]
    assert "refused to arm" in refused and "plant down" in refused, refused
    assert rc == 143 and "Traceback" not in err, err[-1500:]
