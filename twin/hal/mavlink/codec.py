"""The wire codec: MAVLink 2 framing constants (defined here once), and hand-written framing
and decoding of the four per-step messages (the lockstep hot path).

pymavlink's generic codec costs 10-20 us per message to pack or decode; a lockstep step
moves four messages (``HIL_ACTUATOR_CONTROLS`` one way, ``DEBUG_FLOAT_ARRAY``,
``ACTUATOR_OUTPUT_STATUS`` and ``HIL_STATE_QUATERNION`` the other), so the generic codec
alone would cap lockstep near 3k steps/s. Here each message is one ``struct`` call, and
the X.25 CRC (CRC-16/MCRF4XX) runs in C from the standard library: ``binascii.crc_hqx``
is the same polynomial unreflected, so the CRC of the bit-reversed bytes, bit-reversed,
is MAVLink's CRC (no ``fastcrc`` wheel needed).

The frames are byte for byte what pymavlink packs (zero-trimmed payloads, the shared
sequence number, the same signature), and decoding accepts what pymavlink accepts; the
tests hold both against pymavlink. Every other message goes through pymavlink.

The payload layouts (MAVLink 2 wire order: fields by size, extensions last) and CRC_EXTRA
values are those of the common dialect; ``docs/mavlink.md`` lists them for C authors.
"""

from __future__ import annotations

import binascii
import hashlib
import math
import struct
import sys
from array import array
from typing import Any

from twin.errors import NonFiniteCommand

__all__ = ["HIL_ACTUATOR_CONTROLS", "HIL_STATE_QUATERNION", "DEBUG_FLOAT_ARRAY",
           "ACTUATOR_OUTPUT_STATUS", "CRC_EXTRA", "PAYLOAD_LEN", "x25_crc", "Framer",
           "decode", "WireMessage", "floats_le", "MAGIC_V2", "MAGIC_V1", "HEADER_LEN_V2",
           "HEADER_LEN_V1", "CHECKSUM_LEN", "IFLAG_SIGNED", "SIGNATURE_LEN", "DFA_FLOATS",
           "WIRE_TYPES", "WIRE_CLASS"]

#: Message ids of the per-step messages.
HIL_ACTUATOR_CONTROLS = 93
HIL_STATE_QUATERNION = 115
DEBUG_FLOAT_ARRAY = 350
ACTUATOR_OUTPUT_STATUS = 375
#: CRC_EXTRA of each (the seed byte MAVLink appends to the CRC of a message's layout).
CRC_EXTRA = {HIL_ACTUATOR_CONTROLS: 47, HIL_STATE_QUATERNION: 4, DEBUG_FLOAT_ARRAY: 232,
             ACTUATOR_OUTPUT_STATUS: 251}

_HAC = struct.Struct("<QQ16fB")                  # time_usec, flags, controls[16], mode
_HSQ = struct.Struct("<Q4ffffiiihhhHHhhh")       # time_usec, q[4], p q r, lat... zacc
_AOS = struct.Struct("<QI32f")                   # time_usec, active, actuator[32]
_DFA_HEAD = struct.Struct("<QH10s")              # time_usec, array_id, name; data[58]
# the leading fields the twin fills: the rest of each payload is zero, and zero-trimming
# cuts it off the wire, so packing these alone gives the same frame, with less work
_HSQ_HEAD = struct.Struct("<Q4ffff")             # time_usec, q[4], p q r
# the host's command: time_usec, flags, controls[0..1] or [0..7], controls[8..14] zero (pad
# bytes), controls[15] the nonce, mode (the same bytes as _HAC with those zeros)
_HAC_BY_N = {2: struct.Struct("<QQ2f52xfB"), 8: struct.Struct("<QQ8f28xfB")}
_AOS_HEADS = {n: struct.Struct(f"<QI{n}f") for n in range(33)}
#: Floats in ``DEBUG_FLOAT_ARRAY.data``.
DFA_FLOATS = 58
#: Full (untrimmed) payload length of each, bytes.
PAYLOAD_LEN = {HIL_ACTUATOR_CONTROLS: _HAC.size, HIL_STATE_QUATERNION: _HSQ.size,
               ACTUATOR_OUTPUT_STATUS: _AOS.size,
               DEBUG_FLOAT_ARRAY: _DFA_HEAD.size + 4 * DFA_FLOATS}

_HEADER = struct.Struct("<BBBBBBBHB")
#: The start byte of a MAVLink 2 frame, and of a MAVLink 1 frame (cut out and counted).
MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
#: Header bytes before the payload (MAVLink 2, MAVLink 1), and the checksum after it.
HEADER_LEN_V2 = _HEADER.size
HEADER_LEN_V1 = 6
CHECKSUM_LEN = 2
#: The incompatibility flag of a signed frame, and the signature's length: link id (1),
#: timestamp (6), the first 6 bytes of the SHA-256.
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
_SIG_HEAD = struct.Struct("<BQ")
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_REV_EXTRA = {k: bytes((_REV8[v],)) for k, v in CRC_EXTRA.items()}
_BIG_ENDIAN = sys.byteorder == "big"


def x25_crc(data: bytes | bytearray, crc_extra: int | None = None) -> int:
    """MAVLink's X.25 CRC (CRC-16/MCRF4XX) of ``data``, then of ``crc_extra`` if given."""
    c = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)
    if crc_extra is not None:
        c = binascii.crc_hqx(bytes((_REV8[crc_extra],)), c)
    return (_REV8[c & 0xFF] << 8) | _REV8[c >> 8]




def _rev16_table() -> array:
    """Each 16-bit value ``c`` of ``crc_hqx`` (on bit-reversed bytes) as MAVLink's CRC,
    ``(rev8(c & 0xFF) << 8) | rev8(c >> 8)``: one look-up a frame instead of four steps
    (built as little-endian bytes, 256 rows of 512, in about a millisecond)."""
    raw = bytearray(1 << 17)
    for hi in range(256):
        row = memoryview(raw)[hi << 9:(hi + 1) << 9]
        row[0::2] = bytes((_REV8[hi],)) * 256   # the low byte of each value: rev8(c >> 8)
        row[1::2] = _REV8                       # the high byte: rev8(c & 0xFF)
    table = array("H")
    table.frombytes(raw)
    if _BIG_ENDIAN:
        table.byteswap()
    return table


_REV16 = _rev16_table()


def _crc(body: bytes | bytearray, msgid: int) -> int:
    return _REV16[binascii.crc_hqx(_REV_EXTRA[msgid],
                                   binascii.crc_hqx(body.translate(_REV8), 0xFFFF))]


def floats_le(values: array) -> bytes:
    """The little-endian bytes of a float32 ``array`` (MAVLink's byte order)."""
    if _BIG_ENDIAN:
        values = array("f", values)
        values.byteswap()
    return values.tobytes()


class Framer:
    """Frames payloads as pymavlink's ``MAVLink.send`` would, sharing its state.

    The sequence number, system/component ids and signing state (key, link id, outgoing
    timestamp) are read from and advanced in the pymavlink codec ``mav``, so frames from
    here and from pymavlink interleave as one stream.
    """

    __slots__ = ("mav",)

    def __init__(self, mav: Any) -> None:
        self.mav = mav

    def frame(self, msgid: int, payload: bytes) -> bytes:
        """One MAVLink 2 frame of ``payload`` (zero-trimmed here), signed if the codec signs."""
        mav = self.mav
        p = payload.rstrip(b"\x00") or payload[:1]
        signing = mav.signing
        signed = signing.sign_outgoing
        body = _HEADER.pack(MAGIC_V2, len(p), IFLAG_SIGNED if signed else 0, 0, mav.seq,
                            mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16) + p
        out = body + _crc(body[1:], msgid).to_bytes(2, "little")
        if signed:
            out += _SIG_HEAD.pack(signing.link_id, signing.timestamp)[:7]
            out += hashlib.sha256(signing.secret_key + out).digest()[:6]
            signing.timestamp += 1
        mav.seq = (mav.seq + 1) & 0xFF
        return out

    def frames(self, items: tuple[tuple[int, bytes], ...]) -> bytes:
        """The frames of ``items`` ((message id, payload) pairs) back to back, as
        :meth:`frame` of each in turn gives them (one datagram's worth: the sequence number
        and the codec's attributes looked up once)."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            return b"".join([self.frame(msgid, payload) for msgid, payload in items])
        seq, system, component = mav.seq, mav.srcSystem, mav.srcComponent
        out = []
        for msgid, payload in items:
            p = payload.rstrip(b"\x00") or payload[:1]
            body = _HEADER.pack(MAGIC_V2, len(p), 0, 0, seq, system, component,
                                msgid & 0xFFFF, msgid >> 16) + p
            out.append(body)
            out.append(_crc(body[1:], msgid).to_bytes(2, "little"))
            seq = (seq + 1) & 0xFF
        mav.seq = seq
        return b"".join(out)

    def sample(self, time_usec: int, q: tuple[float, float, float, float],
               rates: tuple[float, float, float], active: int, actuator: list[float],
               exact: tuple[bytes, int, bytes] | None) -> bytes:
        """The served twin's answer to a step as one datagram: ``DEBUG_FLOAT_ARRAY``
        (``exact`` = (name, array id, data bytes), or None: left out),
        ``ACTUATOR_OUTPUT_STATUS`` and ``HIL_STATE_QUATERNION`` (``rates`` the body
        rates p, q, r), the same bytes as :meth:`debug_float_array`,
        :meth:`actuator_output_status` and :meth:`hil_state_quaternion` in turn."""
        aos = _AOS_HEADS[len(actuator)].pack(time_usec, active, *actuator)
        hsq = _HSQ_HEAD.pack(time_usec, *q, *rates)
        mav = self.mav
        if mav.signing.sign_outgoing:
            items = ((ACTUATOR_OUTPUT_STATUS, aos), (HIL_STATE_QUATERNION, hsq))
            if exact is not None:
                name, array_id, data = exact
                items = ((DEBUG_FLOAT_ARRAY, _DFA_HEAD.pack(time_usec, array_id, name)
                          + data), *items)
            return self.frames(items)
        # unsigned, every step of a served twin: frames() unrolled
        seq, system, component = mav.seq, mav.srcSystem, mav.srcComponent
        head, out = _HEADER.pack, []
        if exact is not None:
            name, array_id, data = exact
            dfa = _DFA_HEAD.pack(time_usec, array_id, name) + data
            p = dfa.rstrip(b"\x00") or dfa[:1]
            body = head(MAGIC_V2, len(p), 0, 0, seq, system, component,
                        DEBUG_FLOAT_ARRAY & 0xFFFF, DEBUG_FLOAT_ARRAY >> 16) + p
            out.append(body)
            out.append(_crc(body[1:], DEBUG_FLOAT_ARRAY).to_bytes(2, "little"))
            seq = (seq + 1) & 0xFF
        p = aos.rstrip(b"\x00") or aos[:1]
        body = head(MAGIC_V2, len(p), 0, 0, seq, system, component,
                    ACTUATOR_OUTPUT_STATUS & 0xFFFF, ACTUATOR_OUTPUT_STATUS >> 16) + p
        out.append(body)
        out.append(_crc(body[1:], ACTUATOR_OUTPUT_STATUS).to_bytes(2, "little"))
        p = hsq.rstrip(b"\x00") or hsq[:1]
        body = head(MAGIC_V2, len(p), 0, 0, (seq + 1) & 0xFF, system, component,
                    HIL_STATE_QUATERNION, 0) + p
        out.append(body)
        out.append(_crc(body[1:], HIL_STATE_QUATERNION).to_bytes(2, "little"))
        mav.seq = (seq + 2) & 0xFF
        return b"".join(out)

    def slim_sample(self, time_usec: int, name: bytes, data: bytes) -> bytes:
        """The one-frame sample (``DEBUG_FLOAT_ARRAY`` ``name``, array id 1, ``data`` the
        little-endian float32 bytes): the served twin's answer to a host that asked for
        it, in place of :meth:`sample`'s three frames."""
        return self.frame(DEBUG_FLOAT_ARRAY, _DFA_HEAD.pack(time_usec, 1, name) + data)

    def command(self, time_usec: int, flags: int, controls: tuple[float, ...], nonce: float,
                mode: int) -> bytes:
        """``HIL_ACTUATOR_CONTROLS`` of the host's command as one frame: ``controls`` the
        first 2 (or 8, with the exact volts) controls, ``controls[8..14]`` zero,
        ``controls[15]`` = ``nonce``; the same bytes as :meth:`hil_actuator_controls` of
        those 16 controls (one ``struct`` call, the zeros as pad bytes).

        Raises
        ------
        NonFiniteCommand
            A control is NaN or Inf (never framed).
        """
        if not math.isfinite(sum(controls)):
            bad = [i for i, c in enumerate(controls) if not math.isfinite(c)]
            if bad:
                raise NonFiniteCommand(f"HIL_ACTUATOR_CONTROLS not framed: controls{bad} are "
                                       f"{[controls[i] for i in bad]}")
        return self.frame(HIL_ACTUATOR_CONTROLS, _HAC_BY_N[len(controls)].pack(
            time_usec, flags, *controls, nonce, mode))

    def hil_actuator_controls(self, time_usec: int, controls: list[float], mode: int,
                              flags: int) -> bytes:
        """``HIL_ACTUATOR_CONTROLS`` (16 controls) as one frame.

        Raises
        ------
        NonFiniteCommand
            A control is NaN or Inf: a motor command is never framed from one (the
            encoder's last line, whatever the layers above did).
        """
        # one sum on the hot path: non-finite if any control is (a finite sum overflowing
        # to Inf only costs the exact check)
        if not math.isfinite(sum(controls)):
            bad = [i for i, c in enumerate(controls) if not math.isfinite(c)]
            if bad:
                raise NonFiniteCommand(f"HIL_ACTUATOR_CONTROLS not framed: controls{bad} are "
                                       f"{[controls[i] for i in bad]}")
        return self.frame(HIL_ACTUATOR_CONTROLS, _HAC.pack(time_usec, flags, *controls, mode))

    def hil_state_quaternion(self, time_usec: int, q: tuple[float, float, float, float],
                             rollspeed: float, pitchspeed: float, yawspeed: float) -> bytes:
        """``HIL_STATE_QUATERNION`` with attitude and body rates (position fields zero)."""
        return self.frame(HIL_STATE_QUATERNION, _HSQ_HEAD.pack(
            time_usec, *q, rollspeed, pitchspeed, yawspeed))

    def actuator_output_status(self, time_usec: int, active: int,
                               actuator: list[float]) -> bytes:
        """``ACTUATOR_OUTPUT_STATUS``; ``actuator`` holds at most 32 values (rest zero)."""
        return self.frame(ACTUATOR_OUTPUT_STATUS,
                          _AOS_HEADS[len(actuator)].pack(time_usec, active, *actuator))

    def debug_float_array(self, time_usec: int, name: bytes, array_id: int,
                          data: bytes) -> bytes:
        """``DEBUG_FLOAT_ARRAY``; ``data`` is the little-endian float32 bytes of at most 58
        values (the rest are zero, trimmed off the wire)."""
        return self.frame(DEBUG_FLOAT_ARRAY,
                          _DFA_HEAD.pack(time_usec, array_id, name) + data)


class WireMessage:
    """A decoded per-step message: the attributes pymavlink's message of that name has,
    plus ``get_type``, ``get_srcSystem``, ``get_srcComponent`` and ``get_msgId``,
    ``src_ids`` (system, component: both at once, for the per-step dispatch) and
    ``signing_link_id``: the frame's signing link (None until a signed link sets it)."""

    __slots__ = ("src_ids", "signing_link_id")
    msgname = ""
    msgid = -1

    def get_type(self) -> str:
        """The message name, as pymavlink's ``get_type``."""
        return self.msgname

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        """The message id."""
        return self.msgid

    def get_srcSystem(self) -> int:  # noqa: N802
        """The sender's system id."""
        return self.src_ids[0]

    def get_srcComponent(self) -> int:  # noqa: N802
        """The sender's component id."""
        return self.src_ids[1]


class _HilActuatorControls(WireMessage):
    __slots__ = ("time_usec", "flags", "controls", "mode")
    msgname, msgid = "HIL_ACTUATOR_CONTROLS", HIL_ACTUATOR_CONTROLS


class _HilStateQuaternion(WireMessage):
    __slots__ = ("time_usec", "attitude_quaternion", "rollspeed", "pitchspeed", "yawspeed")
    msgname, msgid = "HIL_STATE_QUATERNION", HIL_STATE_QUATERNION


class _ActuatorOutputStatus(WireMessage):
    __slots__ = ("time_usec", "active", "actuator")
    msgname, msgid = "ACTUATOR_OUTPUT_STATUS", ACTUATOR_OUTPUT_STATUS


class _DebugFloatArray(WireMessage):
    __slots__ = ("time_usec", "array_id", "name", "data")
    msgname, msgid = "DEBUG_FLOAT_ARRAY", DEBUG_FLOAT_ARRAY


#: The classes :func:`decode` returns (a set: a type test of the per-step dispatch).
WIRE_TYPES = frozenset((_HilActuatorControls, _HilStateQuaternion, _ActuatorOutputStatus,
                        _DebugFloatArray))
#: message id -> the class :func:`decode` returns for it (``type(msg) is`` tests)
WIRE_CLASS = {HIL_ACTUATOR_CONTROLS: _HilActuatorControls,
              HIL_STATE_QUATERNION: _HilStateQuaternion,
              ACTUATOR_OUTPUT_STATUS: _ActuatorOutputStatus,
              DEBUG_FLOAT_ARRAY: _DebugFloatArray}
_ZEROS = bytes(max(PAYLOAD_LEN.values()))
_DFA_DATA = _DFA_HEAD.size


def _hil_actuator_controls(payload: bytes | bytearray) -> WireMessage:
    m = _HilActuatorControls()
    v = _HAC.unpack(payload)
    m.time_usec, m.flags, m.controls, m.mode = v[0], v[1], v[2:18], v[18]
    return m


def _hil_state_quaternion(payload: bytes | bytearray) -> WireMessage:
    m = _HilStateQuaternion()
    v = _HSQ.unpack(payload)
    m.time_usec, m.attitude_quaternion = v[0], v[1:5]
    m.rollspeed, m.pitchspeed, m.yawspeed = v[5], v[6], v[7]
    return m


def _actuator_output_status(payload: bytes | bytearray) -> WireMessage:
    m = _ActuatorOutputStatus()
    v = _AOS.unpack(payload)
    m.time_usec, m.active, m.actuator = v[0], v[1], v[2:]
    return m


def _debug_float_array(payload: bytes | bytearray) -> WireMessage:
    m = _DebugFloatArray()
    m.time_usec, m.array_id, name = _DFA_HEAD.unpack_from(payload)
    m.name = name.split(b"\x00", 1)[0].decode("ascii", "replace")
    data = array("f")
    data.frombytes(payload[_DFA_DATA:])
    if _BIG_ENDIAN:
        data.byteswap()
    m.data = data
    return m


#: message id -> (full payload length, the decoder of a whole payload)
_DECODERS = {HIL_ACTUATOR_CONTROLS: (PAYLOAD_LEN[HIL_ACTUATOR_CONTROLS], _hil_actuator_controls),
             HIL_STATE_QUATERNION: (PAYLOAD_LEN[HIL_STATE_QUATERNION], _hil_state_quaternion),
             ACTUATOR_OUTPUT_STATUS: (PAYLOAD_LEN[ACTUATOR_OUTPUT_STATUS],
                                      _actuator_output_status),
             DEBUG_FLOAT_ARRAY: (PAYLOAD_LEN[DEBUG_FLOAT_ARRAY], _debug_float_array)}


def decode(frame: bytes | bytearray, msgid: int) -> WireMessage | None:
    """Decode a whole MAVLink 2 frame of one of the four messages (its signature, if any,
    already checked); None if its CRC is wrong."""
    plen = frame[1]
    end = 10 + plen
    if frame[end] | (frame[end + 1] << 8) != _crc(frame[1:end], msgid):
        return None
    full, decoder = _DECODERS[msgid]
    # zero-trimmed: the cut zeros put back (a longer payload's extra bytes are ignored)
    m = decoder(frame[10:end] + _ZEROS[:full - plen] if plen < full else frame[10:10 + full])
    m.src_ids, m.signing_link_id = (frame[5], frame[6]), None
    return m
