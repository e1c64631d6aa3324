"""A served twin (``heli2dof rig`` in its own process) under hostile peers on real loopback
sockets: what an outsider on the rig's machine can do with plain sockets, and what the
owner's run must survive."""

from __future__ import annotations

import os
import socket
import time

import pytest
from _mavlink_support import paper_run
from _support import wait_until

from twin.hal.loopback import serve_in_process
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
