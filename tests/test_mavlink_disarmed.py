"""A disarmed host reads the rig's state: it asks (MAV_CMD_REQUEST_MESSAGE) and the rig
answers with a whole sample, in lockstep without stepping, in real time as a stream while
the host keeps asking; while another host holds the rig the request is refused."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _mavlink_support import NONCE, arm, client

from twin.hal import RigBusy, open_rig
from twin.hal.loopback import serve_in_process, serve_in_thread
from twin.hal.mavlink.profile import RIG_WATCHDOG_S

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parent.parent


def test_lockstep_disarmed_reads_give_the_state_without_stepping() -> None:
    with serve_in_process("--params", "quanser-heli", "--lockstep") as served:
        rig = open_rig(served.uri, params="quanser-heli")
        rig.open()
        try:
            before = [rig.read() for _ in range(3)]
            assert [s.seq for s in before] == [0, 0, 0]
            assert all(np.array_equal(s.state, np.zeros(4)) for s in before)
            rig.arm()
            s = rig.read()
            for _ in range(20):
                rig.write(np.array([10.0, 2.0]))
                s = rig.read()
            assert s.seq == 20
            rig.disarm()
            after = [rig.read() for _ in range(3)]
        finally:
            rig.close()
    # the state the last step left, again and again: asking never steps the twin
    assert [a.seq for a in after] == [20, 20, 20]
    for a in after:
        assert np.array_equal(a.state, s.state) and a.t == s.t
    assert not after[-1].flags["rig_armed"]


def test_real_time_disarmed_reads_follow_the_rig_clock() -> None:
    with serve_in_thread("quanser-heli", lockstep=False) as server:
        rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params="quanser-heli")
        rig.open()
        try:
            samples = [rig.read() for _ in range(300)]   # 0.3 s of a 1 kHz rig, streamed
        finally:
            rig.close()
        assert server.stats.steps > 0 and server.session is None
    seqs = [s.seq for s in samples]
    assert bool(np.all(np.diff(seqs) > 0))    # each read a newer sample
    assert all(not s.flags["rig_armed"] for s in samples)
    assert samples[-1].t > samples[0].t


def test_a_disarmed_read_is_refused_while_another_host_holds_the_rig() -> None:
    with serve_in_thread("paper", lockstep=False, watchdog_s=10 * RIG_WATCHDOG_S) as server:
        port = server.address[1]
        owner = client(port)
        assert arm(owner)[0] == 0           # the owner holds the session
        rig = open_rig(f"udpout:127.0.0.1:{port}", params="paper")
        rig.open()
        try:
            with pytest.raises(RigBusy, match="in use by another host"):
                rig.read()
        finally:
            rig.close()
            arm(owner, 0.0, NONCE)
            owner.close()
        assert server.stats.refused.get("state request from another host", 0) >= 1


@pytest.mark.parametrize("mode", [("--lockstep",), ()], ids=["lockstep", "real-time"])
def test_the_minimal_rig_answers_a_disarmed_read(mode) -> None:
    import subprocess

    example = ROOT / "docs" / "examples" / "minimal_rig.py"
    proc = subprocess.Popen([sys.executable, str(example), "--listen", "127.0.0.1:0", *mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("minimal rig on "), proc.stderr.read()
        rig = open_rig("udpout:" + line.split()[-1], params="paper")
        rig.open()
        try:
            samples = [rig.read() for _ in range(5)]
        finally:
            rig.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=60)
    seqs = [s.seq for s in samples]
    assert (seqs == [0] * 5) if mode else bool(np.all(np.diff(seqs) > 0))
