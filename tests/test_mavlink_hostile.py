"""A served twin (``heli2dof rig`` in its own process) under hostile peers on real loopback
sockets: what an outsider on the rig's machine can do with plain sockets, and what the
owner's run must survive."""

from __future__ import annotations

import os
import socket
import time

import pytest
from _mavlink_support import arm, client, controls_frame, paper_run
from _support import wait_until

from twin.hal.loopback import serve_in_process
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import ACTIVE_ARMED, ACTIVE_WATCHDOG
from twin.hal.mavlink.transports import MAX_SOURCES, TcpServer, parse_uri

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
