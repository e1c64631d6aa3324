"""MAVLink 2 link layer shared by the host backend and the served twin.

pymavlink is used only for its per-connection :class:`MAVLink` codec (common dialect,
MAVLink 2), never for ``mavutil``'s import-time dialect globals or its connection classes.
The transports here are small socket wrappers chosen by URI, like
``mavutil.mavlink_connection``: ``udpin:HOST:PORT``, ``udpout:HOST:PORT``,
``tcp:HOST:PORT`` and serial devices (``/dev/ttyUSB0[:BAUD]``, needs ``pyserial``).

Signing (:class:`GuardedMAVLink`): pymavlink 2.4.50 stores a stream's timestamp *before*
it checks the signature, so one forged packet with a future timestamp would make every
later genuine packet "old" and lock the sender out. The guard restores the stream's
previous timestamp whenever the signature check fails: only verified packets advance it.
Outgoing timestamps follow the wall clock (10 us units since 2015-01-01), as the MAVLink
signing spec asks, so a peer that starts later does not reject this side as a stale stream.
"""

from __future__ import annotations

import errno
import hashlib
import ipaddress
import logging
import os
import select
import socket
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from twin.hal.base import LinkLost, RigError, SigningError

__all__ = ["Address", "GuardedMAVLink", "LinkStats", "MavConnection", "parse_uri",
           "load_signing_key", "signing_timestamp_now", "mavlink2"]

log = logging.getLogger(__name__)

Address = Any  #: a transport peer address (``(host, port)`` for UDP, None for streams)

_SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
_MAX_DATAGRAM = 65535


def signing_timestamp_now() -> int:
    """The MAVLink signing timestamp of the wall clock now, in 10 us units."""
    return int(max(time.time() - _SIGNING_EPOCH_S, 0.0) * 100_000)


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte MAVLink signing key from a file (never from the command line).

    The file holds 64 hex digits, or exactly 32 raw bytes, or a passphrase whose SHA-256 is
    the key (MAVProxy's ``signing setup PASSPHRASE`` convention). The key is never logged.

    Raises
    ------
    SigningError
        The file is missing, unreadable or empty.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
        mode = p.stat().st_mode
    except OSError as exc:
        raise SigningError(f"cannot read signing key file {str(p)!r}: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("signing key file %s is readable by group/others; chmod 600 it", p)
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if not text:
        raise SigningError(f"signing key file {str(p)!r} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    return hashlib.sha256(text).digest()


class GuardedMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 codec with the forged-future-timestamp lockout guarded.

    Only a packet whose signature verifies may advance its stream's replay timestamp; a
    failed check leaves the stream state exactly as it was before the packet.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Check the signature; undo pymavlink's timestamp update when it fails."""
        key = (msgbuf[-13], srcSystem, srcComponent)
        table = self.signing.stream_timestamps
        had, previous = key in table, table.get(key)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if not ok:
            if had:
                table[key] = previous
            else:
                table.pop(key, None)
        return ok


@dataclass
class LinkStats:
    """Counters of one connection (all since open)."""

    rx_packets: int = 0
    tx_packets: int = 0
    bad_data: int = 0           #: frames that failed to parse (CRC, length, prefix, ...)
    rejected_signature: int = 0  #: unsigned, wrongly signed or replayed packets
    by_type: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class _Uri:
    kind: str          # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600


def parse_uri(uri: str) -> _Uri:
    """Parse a MAVLink URI (``udpin:``, ``udpout:``, ``tcp:``, serial device path).

    Raises
    ------
    RigError
        The URI is malformed.
    """
    for kind in ("udpin", "udpout", "udp", "tcp"):
        if uri.startswith(kind + ":"):
            rest = uri[len(kind) + 1:]
            host, sep, port = rest.rpartition(":")
            if not sep or not port.isdigit() or not host:
                raise RigError(f"bad MAVLink URI {uri!r}: expected {kind}:HOST:PORT")
            return _Uri("udpin" if kind == "udp" else kind, host, int(port))
    dev = uri[len("serial:"):] if uri.startswith("serial:") else uri
    if dev.startswith("/dev/") or dev.upper().startswith("COM"):
        for sep in (",", ":"):
            base, s, baud = dev.rpartition(sep)
            if s and baud.isdigit():
                return _Uri("serial", device=base, baud=int(baud))
        return _Uri("serial", device=dev)
    raise RigError(f"unsupported rig URI {uri!r}: expected sim:[PRESET], udpin:HOST:PORT, "
                   "udpout:HOST:PORT, tcp:HOST:PORT or a serial device")


def is_loopback(host: str) -> bool:
    """True if ``host`` is a loopback address or resolves only to loopback."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


class _Udp:
    datagram = True

    def __init__(self, u: _Uri) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.remote: Address = None
        if u.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((u.host, u.port))
        else:
            self.remote = (socket.gethostbyname(u.host), u.port)
            self.sock.bind(("127.0.0.1" if is_loopback(u.host) else "0.0.0.0", 0))
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes, addr: Address) -> None:
        dest = addr if addr is not None else self.remote
        if dest is None:
            return
        try:
            self.sock.sendto(data, dest)
        except OSError as exc:  # ECONNREFUSED from a previous ICMP, full buffer: drop
            if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                raise

    def recv(self) -> list[tuple[bytes, Address]]:
        out: list[tuple[bytes, Address]] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            out.append((data, addr))

    def close(self) -> None:
        self.sock.close()


class _Tcp:
    datagram = False

    def __init__(self, u: _Uri) -> None:
        try:
            self.sock = socket.create_connection((u.host, u.port), timeout=5.0)
        except OSError as exc:
            raise LinkLost(f"cannot connect to tcp:{u.host}:{u.port}: {exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise LinkLost(f"tcp send failed: {exc}") from None

    def recv(self) -> list[tuple[bytes, Address]]:
        try:
            data = self.sock.recv(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            raise LinkLost(f"tcp receive failed: {exc}") from None
        if not data:
            raise LinkLost("tcp peer closed the connection")
        return [(data, None)]

    def close(self) -> None:
        self.sock.close()


class _Serial:
    datagram = False

    def __init__(self, u: _Uri) -> None:
        try:
            import serial  # optional: pyserial
        except ModuleNotFoundError:
            raise RigError("serial MAVLink rigs need pyserial (pip install pyserial)") from None
        try:
            self.port = serial.Serial(u.device, u.baud, timeout=0, write_timeout=0.1)
        except (OSError, serial.SerialException) as exc:
            raise LinkLost(f"cannot open {u.device}: {exc}") from None

    def fileno(self) -> int:
        return int(self.port.fileno())

    def send(self, data: bytes, addr: Address) -> None:
        self.port.write(data)

    def recv(self) -> list[tuple[bytes, Address]]:
        n = self.port.in_waiting
        return [(self.port.read(n), None)] if n else []

    def close(self) -> None:
        self.port.close()


class MavConnection:
    """One MAVLink 2 connection: a transport plus its own codec and signing state.

    Parameters
    ----------
    uri
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` or a serial device.
    system_id, component_id
        This side's MAVLink identity.
    signing_key
        32-byte key: sign everything sent, accept only correctly signed, fresh packets.
    link_id
        Signing link id of this side.
    """

    def __init__(self, uri: str, *, system_id: int, component_id: int,
                 signing_key: bytes | None = None, link_id: int = 0) -> None:
        self.uri = uri
        self.spec = parse_uri(uri)
        transport = {"udpin": _Udp, "udpout": _Udp, "tcp": _Tcp, "serial": _Serial}
        self.transport = transport[self.spec.kind](self.spec)
        self.mav = GuardedMAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.signed = signing_key is not None
        self._dests: list[Address] = [None]
        if signing_key is not None:
            if len(signing_key) != 32:
                raise SigningError("a MAVLink signing key is 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.sign_outgoing = True
            s.link_id = int(link_id)
            s.timestamp = signing_timestamp_now()
            # pymavlink asks this callback for unsigned *and* wrongly signed packets
            # (design.md section 7): accept none of them.
            s.allow_unsigned_callback = self._refuse_unsigned

    # pymavlink writes packed frames through this "file" interface
    def write(self, buf: bytes) -> None:
        """Send one packed frame to the current destinations (pymavlink's file API)."""
        for dest in self._dests:
            self.transport.send(bytes(buf), dest)

    def fileno(self) -> int:
        """The transport's file descriptor (for ``select``)."""
        return self.transport.fileno()

    def send(self, msg: Any, to: list[Address] | None = None) -> None:
        """Pack ``msg`` once and send it to ``to`` (default: the transport's own peer)."""
        if self.signed:
            s = self.mav.signing
            s.timestamp = max(s.timestamp, signing_timestamp_now())
        self._dests = [None] if to is None else to
        if not self._dests:
            return
        self.mav.send(msg)
        self.stats.tx_packets += 1

    def poll(self, timeout: float = 0.0) -> list[tuple[Any, Address]]:
        """Messages received within ``timeout`` s (returns early once data arrived).

        Unparseable frames and packets failing the signing checks are counted and dropped.
        """
        if timeout > 0.0:
            try:
                ready, _, _ = select.select([self.transport], [], [], timeout)
            except (OSError, ValueError):
                return []
            if not ready:
                return []
        out: list[tuple[Any, Address]] = []
        for data, addr in self.transport.recv():
            if self.transport.datagram:
                # A datagram is self-contained: a truncated frame must not swallow the
                # start of the next datagram, so the parser starts afresh each time.
                self.mav.buf = bytearray()
                self.mav.buf_index = 0
                self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mavlink2.MAVError as exc:  # robust parsing makes this rare
                self.stats.bad_data += 1
                log.debug("dropped frame: %s", exc)
                continue
            for m in msgs:
                name = m.get_type()
                if name == "BAD_DATA":
                    if "signature" in str(getattr(m, "reason", "")).lower():
                        self.stats.rejected_signature += 1
                    else:
                        self.stats.bad_data += 1
                    continue
                self.stats.rx_packets += 1
                self.stats.by_type[name] = self.stats.by_type.get(name, 0) + 1
                out.append((m, addr))
        return out

    def close(self) -> None:
        """Release the transport."""
        self.transport.close()

    @staticmethod
    def _refuse_unsigned(mav: Any, msg_id: int) -> bool:
        return False
