"""The MAVLink profile's pure parts: the exact float64 <-> 3 x float32 split, URIs,
attitude conversions, signing keys, the signature verifier and its persisted state."""

from __future__ import annotations

import logging
import math
import struct

import numpy as np
import pytest

from twin.hal import RigError, SigningError, open_rig
from twin.hal.mavlink.bounded import BoundedTable
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import (
    euler_to_quaternion,
    join3,
    quaternion_to_pitch_yaw,
    split3,
    split3_pair,
    step_to_usec,
    usec_to_step,
)
from twin.hal.mavlink.signing import (
    SIGNING_WINDOW,
    SigningState,
    load_signing_key,
    signing_timestamp_now,
)
from twin.hal.mavlink.transports import parse_uri


def test_split3_is_bit_exact_through_float32_wire_packing() -> None:
    rng = np.random.default_rng(1)
    d = np.concatenate([
        rng.standard_normal(20000) * 10.0 ** rng.uniform(-25, 30, 20000),
        [0.0, -0.0, 1.0, -1.0, math.pi, 1e-30, 3e38, np.nextafter(1.0, 2.0)],
    ])
    parts = split3(d)
    # what MAVLink does to each part: pack as little-endian float32 and back
    wire = np.array(struct.unpack(f"<{parts.size}f", struct.pack(f"<{parts.size}f",
                                                                 *parts.reshape(-1).tolist())))
    back = join3(wire.reshape(parts.shape))
    # bit for bit: the signs of zeros and the last mantissa bit survive too
    np.testing.assert_array_equal(back.view(np.uint64), d.view(np.uint64))


def test_split3_passes_non_finite_values_through() -> None:
    back = join3(split3(np.array([np.inf, -np.inf, np.nan])))
    assert back[0] == np.inf and back[1] == -np.inf and np.isnan(back[2])


def test_step_index_round_trips_through_time_usec() -> None:
    for period in (1e-3, 2e-3, 1 / 300):
        for k in (0, 1, 7, 25000, 10**7):
            assert usec_to_step(step_to_usec(k, period), period) == k


@pytest.mark.parametrize("pitch,yaw", [(0.0, 0.0), (0.3, -1.2), (-0.7, 3.0), (0.1, -3.1)])
def test_quaternion_round_trip(pitch: float, yaw: float) -> None:
    p, y = quaternion_to_pitch_yaw(np.array(euler_to_quaternion(pitch, yaw)))
    assert p == pytest.approx(pitch, abs=1e-12) and y == pytest.approx(yaw, abs=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("i", range(4))
def test_a_non_finite_quaternion_gives_nan_angles_not_a_pitch_of_90_deg(i, bad) -> None:
    """A rig's non-finite attitude stays non-finite (the envelope then stops the run on
    it): the sine's clamp max(-1, min(1, nan)) is 1, a made-up pitch of +90 deg."""
    q = list(euler_to_quaternion(0.2, -0.4))
    q[i] = bad
    p, y = quaternion_to_pitch_yaw(np.array(q))
    assert math.isnan(p) and math.isnan(y), (p, y)


def test_uri_parsing() -> None:
    assert parse_uri("udpin:127.0.0.1:14560").kind == "udpin"
    u = parse_uri("udpout:localhost:14561")
    assert (u.kind, u.host, u.port) == ("udpout", "localhost", 14561)
    assert parse_uri("tcp:127.0.0.1:5760").kind == "tcp"
    s = parse_uri("/dev/ttyUSB0:115200")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 115200)
    for bad in ("udpin:14560", "udpout:host:", "http://x", "tcp:host:port"):
        with pytest.raises(RigError):
            parse_uri(bad)
    with pytest.raises(RigError):
        open_rig("udpout:127.0.0.1:1?key=abc")


def test_signing_key_file_formats_and_the_key_is_never_logged(tmp_path, caplog) -> None:
    caplog.set_level(logging.DEBUG)
    key = bytes(range(32))
    (tmp_path / "hex").write_text(key.hex() + "\n")
    (tmp_path / "raw").write_bytes(key)
    (tmp_path / "pass").write_text("correct horse battery staple\n")
    for f in ("hex", "raw", "pass"):
        (tmp_path / f).chmod(0o600)
    assert load_signing_key(tmp_path / "hex") == key
    assert load_signing_key(tmp_path / "raw") == key
    import hashlib
    assert load_signing_key(tmp_path / "pass") == hashlib.sha256(
        b"correct horse battery staple").digest()
    (tmp_path / "open").write_text(key.hex())
    (tmp_path / "open").chmod(0o644)
    load_signing_key(tmp_path / "open")
    assert "readable by group/others" in caplog.text
    with pytest.raises(SigningError):
        load_signing_key(tmp_path / "missing")
    assert key.hex() not in caplog.text and "horse" not in caplog.text


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, b: bytes) -> None:
        self.frames.append(bytes(b))


def _codec(cls: type, key: bytes | None, sysid: int, link_id: int = 0,
           timestamp: int = 10_000_000) -> mavlink2.MAVLink:
    sink = _Sink()
    m = cls(sink, srcSystem=sysid, srcComponent=190)
    m.robust_parsing = True
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = link_id
        m.signing.timestamp = timestamp
    return m


def _frame(m: mavlink2.MAVLink) -> bytes:
    m.heartbeat_send(6, 8, 0, 0, 4)
    return m.file.frames[-1]


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream() -> None:
    """pymavlink 2.4.50 stores a stream's timestamp before it checks the signature; our
    verifier advances a stream only on a verified frame."""
    key, wrong = bytes(32 * [7]), bytes(32 * [9])
    rx = SigningState(key, 1)
    legit = _codec(mavlink2.MAVLink, key, 255, link_id=2, timestamp=signing_timestamp_now())
    assert rx.verify(_frame(legit))
    # attacker: same link id / system / component, wrong key, timestamp a year ahead
    forger = _codec(mavlink2.MAVLink, wrong, 255, link_id=2,
                    timestamp=legit.signing.timestamp + 365 * 86400 * 100_000)
    assert not rx.verify(_frame(forger))
    assert rx.verify(_frame(legit))


def test_verifier_rejects_unsigned_wrong_key_replayed_and_stale() -> None:
    key = bytes(32 * [7])
    rx = SigningState(key, 1)
    now = signing_timestamp_now()
    assert not rx.verify(_frame(_codec(mavlink2.MAVLink, None, 255)))
    assert not rx.verify(_frame(_codec(mavlink2.MAVLink, bytes(32), 255, timestamp=now)))
    good = _frame(_codec(mavlink2.MAVLink, key, 255, timestamp=now))
    assert rx.verify(good)
    assert not rx.verify(good)  # replay
    # a stream never seen before must be fresh (within the one-minute window)
    old = _codec(mavlink2.MAVLink, key, 254, timestamp=now - 2 * SIGNING_WINDOW)
    assert not rx.verify(_frame(old))


def test_signing_state_persists_and_a_restart_cannot_be_replayed_into(tmp_path) -> None:
    key = bytes(32 * [7])
    (tmp_path / "k").write_text(key.hex())
    (tmp_path / "k").chmod(0o600)
    first = SigningState.beside(tmp_path / "k", 1)
    assert first.state_file == tmp_path / "k.link1.json"
    frame = _frame(_codec(mavlink2.MAVLink, key, 255, link_id=2,
                          timestamp=signing_timestamp_now()))
    assert first.verify(frame)
    first.save(tx_timestamp=123, force=True)
    assert oct(first.state_file.stat().st_mode & 0o777) == "0o600"
    restarted = SigningState.beside(tmp_path / "k", 1)
    assert not restarted.verify(frame)  # captured before the restart: refused
    assert restarted.tx_floor == 124
    fresh = SigningState(key, 1)  # without the file the replay would have passed
    assert fresh.verify(frame)
    first.state_file.write_text("{not json")
    with pytest.raises(SigningError, match="unreadable"):
        SigningState.beside(tmp_path / "k", 1)


def test_bounded_table_evicts_the_least_recently_used() -> None:
    t = BoundedTable(3)
    for k in range(3):
        t[k] = k
    t.touch(0)
    t[3] = 3
    assert list(t) == [2, 0, 3]
    assert 1 not in t and len(t) == 3 and t.evicted == 1


def test_split3_pair_equals_split3() -> None:
    rng = np.random.default_rng(2)
    for a, b in rng.standard_normal((500, 2)) * 10.0 ** rng.uniform(-5, 3, (500, 2)):
        assert split3_pair(a, b) == split3(np.array((a, b))).reshape(-1).tolist()
