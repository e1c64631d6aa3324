"""The rig states its profile (full scale, period, limits, envelope) and the messages it
sends; the host compares them with its own parameters at open and refuses a mismatch."""

from __future__ import annotations

import pytest
from _mavlink_support import paper_run

from twin.hal import LinkLost, ProfileMismatch, open_rig
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.link import mavlink2
from twin.plant.params import load_params

pytestmark = pytest.mark.network


def without(datagram: bytes, msgid: int) -> bytes:
    """``datagram`` (unsigned MAVLink 2 frames) without the frames of ``msgid``."""
    out, i = b"", 0
    while i < len(datagram):
        n = 12 + datagram[i + 1]
        if int.from_bytes(datagram[i + 7:i + 10], "little") != msgid:
            out += datagram[i:i + n]
        i += n
    return out


def test_a_rig_with_another_full_scale_is_refused_at_open() -> None:
    """The lab case: a rig whose full scale is 24/15 V driven by a host that would scale
    controls to 256 V (or the reverse) applies the wrong voltages; open refuses it."""
    with serve_in_thread("quanser-heli", lockstep=True) as server:
        rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params="paper")
        with pytest.raises(ProfileMismatch) as e:
            rig.open()
        msg = str(e.value)
        assert "H2D_FS_P = 24 on the rig, 256 here" in msg and "H2D_FS_Y = 15" in msg
        assert not server.armed and server.twin.steps == 0


def test_a_rig_at_another_rate_is_refused_at_open(tmp_path) -> None:
    p500 = load_params("paper").replace(control_rate_hz=500.0, name="paper-500hz")
    with serve_in_thread(p500, lockstep=True) as server:
        rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params="paper")
        with pytest.raises(ProfileMismatch, match="H2D_PERIOD = 0.002 on the rig, 0.001 here"):
            rig.open()


def test_a_rig_that_states_no_profile_is_refused() -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        server._send_profile = lambda msg, addr: None  # firmware without PARAM_VALUE
        rig = open_rig(f"udpout:127.0.0.1:{server.address[1]}", params="paper")
        rig.rig.connect_timeout = 3.0   # its HEARTBEAT must come within it, on a loaded machine
        with pytest.raises(ProfileMismatch, match="does not state its profile"):
            rig.open()


@pytest.mark.parametrize("omit", ["ACTUATOR_OUTPUT_STATUS", "DEBUG_FLOAT_ARRAY"])
def test_samples_without_a_required_message_stop_the_host(omit: str) -> None:
    """ACTUATOR_OUTPUT_STATUS is required, and H2D_X64 once the rig advertises it (the
    three-message form: a rig that does not offer the one-frame sample)."""
    with serve_in_thread("paper", lockstep=True, slim=False) as server:
        frame_answer = server._frame_answer
        msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{omit}")
        server._frame_answer = lambda: without(frame_answer(), msgid)
        # the lack is told at the link timeout; the first sample must come within it
        run = paper_run(f"udpout:127.0.0.1:{server.address[1]}", 0.1, link_timeout=2.0)
    assert run.stopped_early and isinstance(run.error, LinkLost), run.stop_reason
    assert f"HIL_STATE_QUATERNION arrives without {omit}" in run.stop_reason
