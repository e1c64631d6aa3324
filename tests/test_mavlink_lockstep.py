"""Lockstep equivalence: the paper scenario through MavlinkRig against the served twin
gives the same trajectory as sim: (real packets on loopback UDP)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _mavlink_support import max_diff, paper_run

from twin.hal.loopback import serve_in_thread

pytestmark = pytest.mark.network

DURATION_S = 2.0  # 2000 control steps of the paper scenario (the full 25 s: tools/)


def _paper_run(uri: str):
    return paper_run(uri, DURATION_S)


@pytest.fixture(scope="module")
def sim_run():
    return _paper_run("sim:")


def test_lockstep_matches_sim_within_1e9_rad(sim_run, record_property) -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        mav = _paper_run(f"udpout:127.0.0.1:{server.address[1]}")
        assert server.stats.steps == DURATION_S * 1000
    assert not mav.stopped_early, mav.stop_reason
    d = max_diff(sim_run, mav)
    record_property("lockstep_max_diff", json.dumps(d))
    assert d["state"] <= 1e-9 and d["true_state"] <= 1e-9
    # the exact supplement makes it bit-for-bit, not just within tolerance
    assert d == {"state": 0.0, "true_state": 0.0, "tau": 0.0, "u_sent": 0.0, "t": 0.0}
    assert np.array_equal(mav.log.seq[:mav.log.n], np.arange(mav.log.n))


def test_float32_only_profile_is_close_but_not_exact(sim_run, record_property) -> None:
    """A lab rig without the H2D_X64 supplement: only float32 messages. Honest figure."""
    with serve_in_thread("paper", lockstep=True, exact=False) as server:
        mav = _paper_run(f"udpout:127.0.0.1:{server.address[1]}")
    assert not mav.stopped_early, mav.stop_reason
    n = mav.log.n
    diff = float(np.max(np.abs(sim_run.log.state_measured[:n, :2]
                               - mav.log.state_measured[:n, :2])))
    record_property("float32_profile_max_angle_diff_rad", diff)
    assert 0.0 < diff < 1e-4


def test_a_ground_station_sees_heartbeat_and_attitude() -> None:
    """Plain pymavlink mavutil (as MAVProxy uses it), in its own process: its dialect
    globals stay out of this one."""
    with serve_in_thread("paper", lockstep=False) as server:
        code = textwrap.dedent(f"""
            from pymavlink import mavutil
            c = mavutil.mavlink_connection("udpout:127.0.0.1:{server.address[1]}",
                                           source_system=254)
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            att = c.recv_match(type="ATTITUDE", blocking=True, timeout=5)
            print(hb.type, hb.get_srcSystem(), round(att.pitch, 6))
        """)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=30, env={**os.environ, "MAVLINK20": "1"})
    assert out.returncode == 0, out.stderr
    mav_type, sysid, _pitch = out.stdout.split()
    assert (int(mav_type), int(sysid)) == (4, 1)  # MAV_TYPE_HELICOPTER, system 1


def _samples_through(server_slim: bool, host_slim: bool, preset: str, steps: int = 200):
    """``steps`` lockstep samples of a fixed command sequence, and the host's received
    message counts by type (the served twin: real loopback sockets)."""
    from twin.hal.mavlink.host import MavlinkRig
    from twin.plant.params import resolve_params

    p = resolve_params(preset)
    with serve_in_thread(p, lockstep=True, slim=server_slim) as server:
        rig = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", p, slim=host_slim)
        rig.open()
        try:
            rig.arm()
            out = []
            for k in range(steps):
                s = rig.read()
                out.append(s)
                rig.write(np.array([3.0 * np.sin(0.05 * k), 2.0 * np.cos(0.03 * k)]))
            slim_session = server.session.slim
            by_type = dict(rig.conn.stats.by_type)
        finally:
            rig.close()
    return out, by_type, slim_session


def _sent(flags: dict) -> dict:
    """A sample's flags as the rig sent them (the host's own ``resent`` note left out)."""
    return {k: v for k, v in flags.items() if k != "resent"}


@pytest.mark.parametrize("preset", ["paper", "quanser-aero"])
def test_the_one_frame_sample_carries_what_the_three_messages_do(preset: str) -> None:
    # a host that asks (arm param3 = 1) gets H2D_S64 alone from a rig that offers it; a
    # host that does not ask, or a rig that does not offer it, the three messages: every
    # pairing reads the same samples, bit for bit (flags and rotor speeds included)
    runs = {(srv, host): _samples_through(srv, host, preset)
            for srv in (True, False) for host in (True, False)}
    slim, by_type, session = runs[(True, True)]
    assert session and by_type.get("HIL_STATE_QUATERNION", 0) == 0
    assert by_type.get("ACTUATOR_OUTPUT_STATUS", 0) == 0
    assert by_type["DEBUG_FLOAT_ARRAY"] >= len(slim)
    for key, (samples, types, session) in runs.items():
        if key != (True, True):   # the old message set, both ways round
            assert not session and types["HIL_STATE_QUATERNION"] >= len(samples), key
        for a, b in zip(samples, slim, strict=True):
            # "resent" is the host's own note that an answer came late (over 10 ms: a
            # loaded machine), not part of the sample: left out
            assert (a.seq, a.t, _sent(a.flags)) == (b.seq, b.t, _sent(b.flags)), key
            for x, y in ((a.state, b.state), (a.tau, b.tau), (a.true_state, b.true_state),
                         (a.rotor_speed, b.rotor_speed)):
                assert (x is None and y is None) or np.array_equal(x, y), key
    assert (slim[-1].rotor_speed is not None) == (preset == "quanser-aero")
    assert slim[-1].flags["rig_armed"] and abs(slim[-1].state[0]) > 0.0


def test_a_one_frame_sample_with_a_malformed_active_word_is_never_read() -> None:
    # the active word travels as two float32 halves; halves that are not integers in
    # [0, 2^16) (a NaN, a fraction, a negative) are bad data, never a sample
    import struct

    from twin.hal.base import LinkLost
    from twin.hal.mavlink.host import MavlinkRig
    from twin.plant.params import resolve_params

    p = resolve_params("paper")
    with serve_in_thread(p, lockstep=True) as server:
        rig = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", p, link_timeout=0.5)
        rig.open()
        try:
            rig.arm()
            for _ in range(2):   # the arm's sample (step 0) and step 1: read, then write
                rig.read()
                rig.write(np.zeros(2))
            rig.read()   # step 2: nothing of the good ones is left in flight
            frame = server._frame_answer

            def bad_halves() -> bytes:
                good = frame()   # one DEBUG_FLOAT_ARRAY: data[39] is at 10 + 20 + 4 * 39
                at = 10 + 20 + 4 * 39
                return server.conn.framer().slim_sample(
                    server._answer[1], b"H2D_S64",
                    good[30:at] + struct.pack("<2f", float("nan"), 0.5))

            server._frame_answer = bad_halves
            rig.write(np.zeros(2))
            bad0 = rig.conn.stats.bad_data
            with pytest.raises(LinkLost):
                rig.read()
            assert rig.conn.stats.bad_data > bad0
        finally:
            rig.close()
