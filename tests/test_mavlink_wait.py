"""The lockstep wait: the spin policy is one named default, and the kept ``poll`` object
follows the transport's sockets (a new owner's socket, a closed one)."""

from __future__ import annotations

import socket
import time

import pytest

from twin.hal.base import RigError
from twin.hal.mavlink import profile
from twin.hal.mavlink.link import MavConnection

#: A wait's timeout here: long beside any wake-up on a loaded machine (load 9 on 2 cores),
#: so that a wait that returns before it was woken by the datagram, not timed out. The
#: tests assert "returned before its timeout", never a latency (timings: tools/).
LONG_S = 10.0


def test_the_spin_policy_is_the_profiles_default_and_checked(monkeypatch) -> None:
    assert profile.LOCKSTEP_SPIN_POLICY in profile.SPIN_POLICIES
    monkeypatch.setattr(profile, "LOCKSTEP_SPIN_POLICY", "never")
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1)
    try:
        assert conn.spin_policy == "never"
    finally:
        conn.close()
    with pytest.raises(RigError, match="spin policy"):
        MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1, spin_policy="fast")


@pytest.mark.network
@pytest.mark.parametrize("policy", ["adaptive", "always", "never"])
def test_the_wait_wakes_for_the_owner_and_the_others_after_a_new_owner(policy) -> None:
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy=policy)
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        for p in peers:
            p.bind(("127.0.0.1", 0))
        hb = conn.pack([conn.mav.heartbeat_encode(2, 0, 0, 0, 0, 3)])
        port = conn.local_address[1]
        assert conn.poll(0.02, 0.0003, True) == []          # nothing: the wait times out
        for owner in peers[:2]:   # the owner changes: the poll follows its new socket
            conn.priority = owner.getsockname()
            for who in (owner, peers[2]):
                who.sendto(hb, ("127.0.0.1", port))
                t0 = time.perf_counter()
                got, polls = [], 0
                while not got and polls < 3:   # a datagram over the budget reads as none
                    got = conn.poll(LONG_S, 0.0003, True)
                    polls += 1
                took = time.perf_counter() - t0
                assert [a for _, a in got] == [who.getsockname()], (policy, polls, took)
                # woken by the datagram: no poll ran to its timeout
                assert took < LONG_S, f"{policy}: {polls} polls took {took:.3f} s"
    finally:
        for p in peers:
            p.close()
        conn.close()


@pytest.mark.network
def test_a_closed_transport_is_not_waited_on() -> None:
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1)
    assert conn.poll(0.01) == []
    conn.transport.sock.close()
    t0 = time.perf_counter()
    assert conn.poll(LONG_S) == []
    took = time.perf_counter() - t0
    assert took < LONG_S / 2, f"the closed socket's poll waited {took:.3f} s"


@pytest.mark.network
def test_the_hosts_kernel_timed_read_waits_reads_and_times_out() -> None:
    """udpout (the host's link): recv_wait blocks for the datagram and reads it in one
    call, returns nothing after its timeout, and every other read stays non-blocking."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    conn = MavConnection(f"udpout:127.0.0.1:{peer.getsockname()[1]}", system_id=1,
                         component_id=1)
    try:
        t = conn.transport
        if getattr(t, "recv_wait", None) is None:
            pytest.skip("no kernel-timed read on this OS")
        t0 = time.perf_counter()
        assert t.recv_wait(0.02) == [] and conn.poll(0.0) == []   # times out; no block
        took = time.perf_counter() - t0
        assert 0.015 < took < LONG_S, f"recv_wait(0.02) returned after {took:.4f} s"
        conn.send_raw(b"ping")
        data, addr = peer.recvfrom(100)
        hb = conn.pack([conn.mav.heartbeat_encode(2, 0, 0, 0, 0, 3)])
        peer.sendto(hb + hb, addr)
        peer.sendto(hb, addr)
        got = conn.poll(1.0, 0.0, True)        # the first datagram (two frames) only
        assert [m.get_type() for m, _ in got] == ["HEARTBEAT", "HEARTBEAT"]
        assert len(conn.poll(LONG_S)) == 1       # then the rest (its SO_RCVTIMEO: LONG_S)
        t0 = time.perf_counter()
        assert conn.poll(0.0) == []              # not blocking for the kept receive timeout
        took = time.perf_counter() - t0
        assert took < LONG_S / 2, f"poll(0.0) blocked for {took:.3f} s"
    finally:
        conn.close()
        peer.close()


def test_the_runnable_task_count_is_read_where_the_os_tells() -> None:
    from twin.hal.mavlink.link import runnable_tasks, usable_cores

    n = runnable_tasks()
    if n is None:
        pytest.skip("no /proc/loadavg on this OS")
    assert n >= 1            # the reader itself is running
    assert usable_cores() >= 1


def test_the_adaptive_wait_reads_the_count_from_a_kept_descriptor() -> None:
    """The contention count of the adaptive wait reads /proc/loadavg again from its start
    on one kept descriptor (one system call, not open/read/close every 16 or 64 spinning
    polls); closed with the connection."""
    import os

    from twin.hal.mavlink.link import runnable_tasks

    if runnable_tasks() is None:
        pytest.skip("no /proc/loadavg on this OS")
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy="adaptive")
    fd = conn._loadavg_fd
    try:
        assert fd is not None
        assert [runnable_tasks(fd) >= 1 for _ in range(3)] == [True] * 3   # rereads
    finally:
        conn.close()
    assert conn._loadavg_fd is None
    with pytest.raises(OSError):
        os.fstat(fd)   # closed
    never = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                          spin_policy="never")
    try:
        assert never._loadavg_fd is None   # no count, no descriptor
    finally:
        never.close()


def _spin_states(conn: MavConnection, polls: int) -> list[bool]:
    """``conn.spinning`` after each of ``polls`` spinning polls, each of which hits (a
    heartbeat from a stranger's socket sent before it, within that source's burst of
    frames: the hits keep the spin on)."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        hb = conn.pack([conn.mav.heartbeat_encode(2, 0, 0, 0, 0, 3)])
        to = ("127.0.0.1", conn.local_address[1])
        states = []
        for _ in range(polls):
            peer.sendto(hb, to)
            assert len(conn.poll(LONG_S, 0.001, True)) == 1
            states.append(conn.spinning)
        return states
    finally:
        peer.close()


class _Preempted:
    """A forged ``getrusage``: ``per_call`` more involuntary context switches a call."""

    def __init__(self, per_call: int) -> None:
        self.n, self.per_call = 0, per_call

    def __call__(self, who):
        self.n += self.per_call
        return type("Usage", (), {"ru_nivcsw": self.n})()


@pytest.mark.network
@pytest.mark.parametrize(("policy", "runnable", "spins"), [
    ("adaptive", lambda cores: cores, True),       # a core left for each: spin
    ("adaptive", lambda cores: cores + 1, False),  # a task waits for a core: never spin
    ("always", lambda cores: cores + 1, True),     # judged by its hits only
    ("never", lambda cores: 0, False)])
def test_the_adaptive_spin_stops_while_more_tasks_are_runnable_than_cores(
        monkeypatch, policy, runnable, spins) -> None:
    # a lab PC busy with other work: a lockstep side that spun there held a core that a
    # runnable task waited for. The count is the machine's (a unit test: it is forged here)
    from twin.hal.mavlink import link

    cores = link.usable_cores()
    monkeypatch.setattr(link, "runnable_tasks", lambda fd=None: runnable(cores))
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy=policy)
    try:
        # counted from the first spinning poll on: paused once a second count agrees,
        # SPIN_PROBE_EVERY polls later (17), and still after SPIN_LOAD_EVERY more
        states = _spin_states(conn, link.SPIN_PROBE_EVERY + 1)
        states += _spin_states(conn, link.SPIN_LOAD_EVERY + 1)
        k = link.SPIN_PROBE_EVERY
        assert states[k] is spins and states[-1] is spins, (policy, cores, states)
    finally:
        conn.close()


@pytest.mark.network
def test_one_count_over_the_cores_does_not_pause_the_spin(monkeypatch) -> None:
    # a helper thread of the host or the rig, runnable for microseconds as the count is
    # read, made a whole pause (1 024 calls) of a run on an otherwise idle machine
    from twin.hal.mavlink import link

    cores = link.usable_cores()
    counts = iter([cores] + [cores + 1] + [cores] * 1000)   # (the first: at the open)
    monkeypatch.setattr(link, "runnable_tasks", lambda fd=None: next(counts))
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy="adaptive")
    try:
        # (two sockets: each within its source's burst of frames)
        states = _spin_states(conn, link.SPIN_LOAD_EVERY + 1)
        states += _spin_states(conn, link.SPIN_LOAD_EVERY + 1)
        assert all(states), states
    finally:
        conn.close()


@pytest.mark.network
@pytest.mark.parametrize("counted", [True, False], ids=["load counted", "not counted"])
def test_preemptions_pause_the_spin_only_where_the_os_counts_no_runnable_tasks(
        monkeypatch, counted) -> None:
    # the host and the rig preempting each other on one core (the other one free) paused
    # the spin, and their wake-ups then crossed cores: where the runnable tasks are
    # counted, preemptions alone no longer pause it; elsewhere they still do
    from twin.hal.mavlink import link

    cores = link.usable_cores()
    monkeypatch.setattr(link, "runnable_tasks", lambda fd=None: cores if counted else None)
    monkeypatch.setattr(link, "_rusage", _Preempted(link.SPIN_PREEMPTIONS))
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy="adaptive")
    try:
        states = _spin_states(conn, 2 * link.SPIN_PROBE_EVERY + 2)
        assert states[-1] is counted, states
    finally:
        conn.close()


@pytest.mark.network
def test_a_pause_for_load_ends_only_if_a_core_is_free_by_then(monkeypatch) -> None:
    # the count is taken again as a pause ends: a machine still loaded then gets no
    # spin until the next count (SPIN_LOAD_EVERY calls later), and a free one spins at once
    from twin.hal.mavlink import link

    monkeypatch.setattr(link, "SPIN_CONTENDED_CALLS", 32)
    cores = link.usable_cores()
    load = [cores + 1]
    monkeypatch.setattr(link, "runnable_tasks", lambda fd=None: load[0])
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         spin_policy="adaptive")
    try:
        # counts over at calls 1 and 17: paused for calls 17-48; still over as that pause
        # ends (call 49): paused again at once, for calls 49-80; free as that one ends
        states = _spin_states(conn, 49)
        load[0] = cores
        states += _spin_states(conn, 32)
        assert states[:16] == [True] * 16, states
        assert states[16:80] == [False] * 64, states
        assert states[80] is True, states
    finally:
        conn.close()
