"""The hand-written codec of the per-step messages packs what pymavlink packs, byte for
byte, and decodes what pymavlink decodes (signed or not, zero-trimmed or not)."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest

from twin.hal.mavlink.codec import CRC_EXTRA, PAYLOAD_LEN, Framer, decode, x25_crc
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.profile import split3, split3_bytes
from twin.hal.mavlink.signing import SigningState


def codec(key: bytes | None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=3)
    mav.seq = 250  # the wrap-around is shared too
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 5
        mav.signing.timestamp = 123456789
    return mav


def messages(mav: mavlink2.MAVLink) -> list[tuple[object, tuple]]:
    """(pymavlink message, the Framer method and arguments for the same message)."""
    controls = [0.25, -0.5] + [0.0] * 13 + [12345.0]
    data = [1.5, -2.25, 3e-8] + [0.0] * 55
    return [
        (mav.hil_actuator_controls_encode(7000, controls, 128, (1 << 32) | 1),
         ("hil_actuator_controls", 7000, controls, 128, (1 << 32) | 1)),
        (mav.hil_actuator_controls_encode(0, [0.0] * 16, 0, 0),   # all zero: one byte left
         ("hil_actuator_controls", 0, [0.0] * 16, 0, 0)),
        (mav.hil_state_quaternion_encode(9000, (0.9, 0.1, -0.2, 0.3), 0.5, -0.25, 2.0,
                                         0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
         ("hil_state_quaternion", 9000, (0.9, 0.1, -0.2, 0.3), 0.5, -0.25, 2.0)),
        (mav.actuator_output_status_encode(9000, (1 << 31) | 3, [1.0, -2.0, 3.5, 4.0]
                                           + [0.0] * 28),
         ("actuator_output_status", 9000, (1 << 31) | 3, [1.0, -2.0, 3.5, 4.0])),
        (mav.debug_float_array_encode(9000, b"H2D_X64", 1, data),
         ("debug_float_array", 9000, b"H2D_X64", 1, struct.pack("<3f", *data[:3]))),
        # the host's command: 2 or 8 controls, the nonce in controls[15], the rest zero
        (mav.hil_actuator_controls_encode(7000, controls, 128, 1),
         ("command", 7000, 1, (0.25, -0.5), 12345.0, 128)),
        (mav.hil_actuator_controls_encode(
            3000, [0.5, -0.75, 12.0, -3.0, 1e-7, -2e-7, 1e-15, 0.0] + [0.0] * 7 + [77.0], 0,
            (1 << 32) | 1),
         ("command", 3000, (1 << 32) | 1, (0.5, -0.75, 12.0, -3.0, 1e-7, -2e-7, 1e-15, 0.0),
          77.0, 0)),
        # the one-frame sample (H2D_S64): a DEBUG_FLOAT_ARRAY
        (mav.debug_float_array_encode(9000, b"H2D_S64", 1, data),
         ("slim_sample", 9000, b"H2D_S64", struct.pack("<3f", *data[:3]))),
    ]


def plain(value: object) -> object:
    return value if isinstance(value, int | float | str) else list(value)


@pytest.mark.parametrize("key", [None, os.urandom(32)], ids=["unsigned", "signed"])
def test_frames_are_pymavlinks_byte_for_byte(key: bytes | None) -> None:
    ref, mine = codec(key), codec(key)
    framer = Framer(mine)
    for msg, (method, *args) in messages(ref):
        expected = msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256  # what MAVLink.send does after pack
        assert getattr(framer, method)(*args) == expected, method
        assert mine.seq == ref.seq and mine.signing.timestamp == ref.signing.timestamp


@pytest.mark.parametrize("key", [None, os.urandom(32)], ids=["unsigned", "signed"])
@pytest.mark.parametrize("exact", [True, False], ids=["exact", "float32"])
def test_the_rigs_answer_is_pymavlinks_three_frames(key: bytes | None, exact: bool) -> None:
    """Framer.sample (the served twin's datagram) is pymavlink's DEBUG_FLOAT_ARRAY,
    ACTUATOR_OUTPUT_STATUS and HIL_STATE_QUATERNION packed in turn, byte for byte."""
    ref, mine = codec(key), codec(key)
    data = [1.5, -2.25, 3e-8] + [0.0] * 55
    q, rates = (0.9, 0.1, -0.2, 0.3), (0.5, -0.25, 2.0)
    refs = [m for m in (
        ref.debug_float_array_encode(9000, b"H2D_X64", 1, data) if exact else None,
        ref.actuator_output_status_encode(9000, (1 << 31) | 3, [1.0, -2.0, 0.0, 4.0, 7.5]
                                          + [0.0] * 27),
        ref.hil_state_quaternion_encode(9000, q, *rates, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        if m is not None]
    expected = b""
    for msg in refs:
        expected += msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
    ex = (b"H2D_X64", 1, struct.pack("<3f", *data[:3])) if exact else None
    got = Framer(mine).sample(9000, q, rates, (1 << 31) | 3, [1.0, -2.0, 0.0, 4.0, 7.5], ex)
    assert got == expected
    assert mine.seq == ref.seq and mine.signing.timestamp == ref.signing.timestamp


@pytest.mark.parametrize("exact", [True, False], ids=["exact", "float32"])
def test_the_rigs_answer_wraps_the_sequence_and_keeps_an_all_zero_payload(exact) -> None:
    """The unrolled unsigned framing: sequence numbers 254, 255, 0 and the first byte of a
    payload that is all zeros (step 0, nothing armed), as pymavlink packs them."""
    ref, mine = codec(None), codec(None)
    ref.seq = mine.seq = 254 if exact else 255
    zeros32 = [0.0] * 32
    refs = [m for m in (
        ref.debug_float_array_encode(0, b"H2D_X64", 1, [0.0] * 58) if exact else None,
        ref.actuator_output_status_encode(0, 0, zeros32),
        ref.hil_state_quaternion_encode(0, (0.0,) * 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                        0)) if m is not None]
    expected = b""
    for msg in refs:
        expected += msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
    ex = (b"H2D_X64", 1, b"") if exact else None
    got = Framer(mine).sample(0, (0.0,) * 4, (0.0,) * 3, 0, [0.0] * 4, ex)
    assert got == expected and mine.seq == ref.seq


def test_the_command_is_never_framed_from_a_non_finite_control() -> None:
    from twin.errors import NonFiniteCommand

    framer = Framer(codec(None))
    for bad in ((float("nan"), 0.0), (0.0, 0.1, float("inf"), 0, 0, 0, 0, 0)):
        with pytest.raises(NonFiniteCommand, match="not framed"):
            framer.command(1000, 1, bad, 5.0, 128)


def test_decode_reads_pymavlink_frames_and_rejects_a_bad_crc() -> None:
    mav = codec(None)
    parser = mavlink2.MAVLink(None)
    for msg, _ in messages(mav):
        frame = bytearray(msg.pack(mav))
        msgid = msg.get_msgId()
        ours, theirs = decode(frame, msgid), parser.decode(bytearray(frame))
        assert ours.get_type() == theirs.get_type()
        assert (ours.get_srcSystem(), ours.get_srcComponent()) == (7, 3)
        for name in ours.__slots__:
            assert plain(getattr(ours, name)) == plain(getattr(theirs, name)), name
        frame[10] ^= 0x40  # a flipped payload bit
        assert decode(frame, msgid) is None


def test_crc_is_mavlinks_x25() -> None:
    for n in (0, 1, 17, 255):
        data = os.urandom(n)
        ref = mavlink2.x25crc(data)
        ref.accumulate(bytes((CRC_EXTRA[93],)))
        assert x25_crc(data, CRC_EXTRA[93]) == ref.crc
    assert set(PAYLOAD_LEN) == set(CRC_EXTRA)
    for msgid, extra in CRC_EXTRA.items():  # the values docs/mavlink.md lists
        assert mavlink2.mavlink_map[msgid].crc_extra == extra


def test_split3_bytes_is_split3() -> None:
    values = [0.1, -0.0, 1e-35, 3.4e38, 1e39, float("nan"), float("inf"), -7.25, 2.0 / 3.0]
    assert split3_bytes(values) == split3(values).astype("<f4").tobytes()


def test_split3_bytes_fast_path_is_split3() -> None:
    """Finite values within float32 (the twin's every step) take the struct path; one
    non-finite or too large value anywhere sends the whole list down the general one."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        values = (rng.standard_normal(13) * 10.0 ** rng.integers(-20, 20, 13)).tolist()
        assert split3_bytes(values) == split3(values).astype("<f4").tobytes()
    for bad in (float("nan"), float("-inf"), 1e39, -3.5e38):
        values = [0.25, bad, -1.0 / 3.0]
        assert split3_bytes(values) == split3(values).astype("<f4").tobytes()


@pytest.mark.network   # a UDP connection on loopback
def test_a_signed_connection_frames_with_fresh_timestamps(tmp_path) -> None:
    """Each datagram's first timestamp is at least the clock's (as ``pack`` does)."""
    conn = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1,
                         signing=SigningState(os.urandom(32), 1))
    try:
        a = conn.framer().hil_state_quaternion(1, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        b = conn.framer().hil_state_quaternion(1, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        ts = [int.from_bytes(f[-12:-6], "little") for f in (a, b)]
        assert ts[1] > ts[0] and conn.signing.verify(a) and conn.signing.verify(b)
    finally:
        conn.close()


def test_the_cutter_skips_an_unknown_flag_byte_by_byte_and_counts_each_frame_once() -> None:
    """A frame whose incompatibility flags hold an unknown bit is no frame: the cutter
    counts it as bad data and resynchronises one byte on, so the whole frame behind it is
    read; a datagram that is one whole frame decodes as one among others; a stream's
    partial frame is left for the next read; every frame decoded is counted once under
    ``rx_packets``, also past the :data:`MAX_TYPES` names ``by_type`` keeps."""
    from twin.hal.mavlink.link import MAX_TYPES
    tx = MavConnection("udpin:127.0.0.1:0", system_id=1, component_id=1)
    rx = MavConnection("udpin:127.0.0.1:0", system_id=2, component_id=1)
    try:
        addr = ("127.0.0.1", 1)
        rx._priority = addr   # the priority peer's budget: nothing here is rate limited
        m = tx.mav
        hac = tx.pack([m.hil_actuator_controls_encode(1000, [0.25] * 16, 128, 1)])
        bad = bytearray(hac)
        bad[2] = 0x02   # an incompatibility flag no one knows
        out: list = []
        assert rx._frames(bytearray(bad + hac), addr, out) == 2 * len(hac)
        assert len(out) == 1 and rx.stats.bad_data >= 1
        alone: list = []
        assert rx._frames(bytearray(hac), addr, alone) == len(hac)
        assert alone[0][0].controls == out[0][0].controls and alone[0][0].time_usec == 1000
        assert rx._frames(bytearray(hac + hac[:20]), addr, out) == len(hac)   # partial: left
        assert rx.stats.rx_packets == 3 == rx.stats.by_type["HIL_ACTUATOR_CONTROLS"]
        rx.stats.by_type.update({f"X{k}": 0 for k in range(MAX_TYPES - 1)})   # the cap
        rx._frames(bytearray(tx.pack([m.heartbeat_encode(6, 8, 0, 0, 0)])), addr, out)
        assert "HEARTBEAT" not in rx.stats.by_type and rx.stats.rx_packets == 4
    finally:
        tx.close()
        rx.close()


def test_the_hosts_join_of_the_exact_supplement_is_join3_bit_for_bit() -> None:
    """The host joins the 39 decoded float32 parts of the exact supplement (numpy on the
    float32 array) to the doubles :func:`join3` gives, bit for bit: zeros of either sign,
    subnormal-small and float32-large values, NaN and the infinities included."""
    from array import array

    from twin.hal.mavlink.host import MavlinkRig
    from twin.hal.mavlink.profile import ACTIVE_ARMED, EXACT_DOUBLES, join3
    from twin.plant.params import load_params

    rng = np.random.default_rng(7)
    specials = [-0.0, 0.0, 1e-30, -3e38, np.nan, np.inf, -np.inf, np.pi]
    rig = MavlinkRig("udpout:127.0.0.1:9", load_params("paper"))   # never opened
    for k in range(200):
        v = rng.standard_normal(EXACT_DOUBLES) * 10.0 ** rng.integers(-8, 8)
        v[k % EXACT_DOUBLES] = specials[k % len(specials)]
        d = array("f")
        d.frombytes(split3_bytes(v.tolist()) + bytes(4 * 19))   # as the decoder gives it
        rig._complete_exact(1000 * k, d, ACTIVE_ARMED, None)
        s = rig._latest
        amp = rig._latest_amp   # the amplifier command, then tau again (as floats)
        assert np.array(amp[2:]).tobytes() == s.tau.tobytes()
        got = np.concatenate(([s.t], s.state, s.tau, amp[:2], s.true_state))
        want = join3(np.frombuffer(d, np.float32, 3 * EXACT_DOUBLES).reshape(3, -1))
        assert got.tobytes() == want.tobytes()
