"""The other transports end to end: TCP with the rig serving it, and serial over a pty
pair (a null-modem cable in software), each bit-exact with sim: in lockstep."""

from __future__ import annotations

import os
import select
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from _mavlink_support import max_diff, paper_run

from twin.hal import ProfileMismatch, open_rig
from twin.hal.loopback import serve_in_process, serve_in_thread

pytestmark = pytest.mark.network


@pytest.fixture(scope="module")
def sim_run():
    return paper_run("sim:", 0.5)


def test_tcp_with_the_rig_serving_equals_sim(sim_run) -> None:
    with serve_in_process("--lockstep", listen="tcp:127.0.0.1:0") as rig:
        assert rig.uri.startswith("tcp:127.0.0.1:")
        run = paper_run(rig.uri, 0.5)
        again = paper_run(rig.uri, 0.5)   # a second connection, a new episode
    for r in (run, again):
        assert not r.stopped_early, r.stop_reason
        assert max_diff(sim_run, r)["true_state"] == 0.0


@contextmanager
def pty_pair() -> Iterator[tuple[str, str]]:
    """Two pty devices joined back to back (what one writes, the other reads)."""
    (m1, s1), (m2, s2) = os.openpty(), os.openpty()
    stop = threading.Event()

    def bridge() -> None:
        while not stop.is_set():
            ready, _, _ = select.select([m1, m2], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                os.write(m2 if fd == m1 else m1, data)

    t = threading.Thread(target=bridge, daemon=True)
    t.start()
    try:
        yield os.ttyname(s1), os.ttyname(s2)
    finally:
        stop.set()
        t.join(2.0)
        for fd in (m1, s1, m2, s2):
            os.close(fd)


def test_serial_over_a_pty_pair_equals_sim(sim_run) -> None:
    pytest.importorskip("serial")
    with pty_pair() as (rig_dev, host_dev), \
            serve_in_thread("paper", lockstep=True, listen=f"{rig_dev}:115200"):
        run = paper_run(f"{host_dev}:115200", 0.5)
    assert not run.stopped_early, run.stop_reason
    assert max_diff(sim_run, run)["true_state"] == 0.0


def test_the_host_refuses_a_real_time_rate_its_link_cannot_carry() -> None:
    """1 kHz samples need about 1 Mbit/s; 57600-baud serial carries 37 kbit/s (80 % of 8N1)."""
    pytest.importorskip("serial")
    with pty_pair() as (rig_dev, host_dev), \
            serve_in_thread("paper", lockstep=False, listen=f"{rig_dev}:57600") as server:
        rig = open_rig(f"{host_dev}:57600", params="paper")
        with pytest.raises(ProfileMismatch, match=r"needs \d+ kbit/s at 1000 Hz.*carries 37 kbit"):
            rig.open()
        assert not server.armed
