"""MAVLink 2 link layer shared by the host backend and the served twin.

pymavlink is used only for its per-connection :class:`MAVLink` codec (common dialect,
MAVLink 2): packing, and decoding of frames this module has already cut out and checked,
except for the four per-step messages, which :mod:`twin.hal.mavlink_wire` frames and
decodes (the same bytes, several times faster; it shares the codec's sequence number and
signing state).
Its ``mavutil`` connection classes and import-time dialect globals are not used. The
transports are small socket wrappers chosen by URI, like ``mavutil.mavlink_connection``:
``udpin:HOST:PORT`` (bind, answer whoever writes), ``udpout:HOST:PORT`` (a connected
socket: the kernel drops datagrams from anyone but the peer), ``tcp:HOST:PORT`` (connect),
``tcpin:HOST:PORT`` (listen, many clients), and serial devices (``/dev/ttyUSB0[:BAUD]``,
needs ``pyserial``, the ``serial`` extra).

Receiving, in order, for every frame (:meth:`MavConnection.poll`):

1. the source's frame budget (a token bucket per source address), so that one flooding
   socket costs little and cannot starve the others: :data:`RATE_LIMIT_FPS` for the
   *priority* peer (the rig's session owner, the host's pinned rig), :data:`SOURCE_LIMIT_FPS`
   for any other; and, while a priority peer is set, one budget shared by all the others
   together (:data:`OTHERS_LIMIT_FPS`), so that the priority peer keeps the link however
   many sockets a flood uses;
2. with a signing key, the signature: a frame that is unsigned, wrongly signed, or not
   newer than its stream's last accepted timestamp is dropped *here*, before it is parsed,
   whatever its message id, and before anyone learns its source (:class:`SigningState`);
3. then it is decoded (CRC, payload): a per-step message by :mod:`twin.hal.mavlink_wire`,
   any other by pymavlink. Unknown message ids are counted in one bucket.

Every table keyed by something a peer controls (sources, signing streams, message names)
has a fixed cap with least-recently-used eviction.
"""

from __future__ import annotations

import errno
import hashlib
import ipaddress
import json
import logging
import os
import select
import socket
import stat
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from twin.hal.base import LinkLost, RigError, SigningError
from twin.hal.mavlink_wire import CRC_EXTRA, Framer, decode

__all__ = ["Address", "LinkStats", "MavConnection", "SigningState", "parse_uri",
           "load_signing_key", "signing_timestamp_now", "is_loopback", "mavlink2",
           "RATE_LIMIT_FPS", "SOURCE_LIMIT_FPS", "OTHERS_LIMIT_FPS", "SIGNING_WINDOW",
           "BoundedTable"]

log = logging.getLogger(__name__)

Address = Any  #: a transport peer address (``(host, port)`` for UDP and TCP, a name else)

_SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
_MAX_DATAGRAM = 65535
_MAGIC_V2, _MAGIC_V1 = 0xFD, 0xFE
_SIGNATURE_LEN = 13

#: Frames per second a single source may send before its frames are dropped unread.
#: Lockstep at its fastest sends about 10k frames/s; the bucket holds a 0.1 s burst.
RATE_LIMIT_FPS = 30_000.0
#: Frames per second any other source than the priority peer may send (0.1 s burst): a
#: ground station sends a few a second, a host before its arm tens.
SOURCE_LIMIT_FPS = 1_000.0
#: Frames per second all sources but the priority peer may send together while one is set
#: (0.1 s burst), however many sockets they use.
OTHERS_LIMIT_FPS = 2_000.0
#: A stream never seen before must be at most this old, in signing units (10 us): one
#: minute, the MAVLink signing spec's window.
SIGNING_WINDOW = 60 * 100_000
#: Caps of the per-peer tables (LRU eviction beyond).
MAX_SOURCES = 256
MAX_STREAMS = 64
MAX_TYPES = 64
#: Datagrams read per poll at most (the rest waits for the next poll: a flood cannot hold
#: the caller's loop).
MAX_DATAGRAMS_PER_POLL = 512
#: A spinning poll that stopped paying is tried again every this many calls; the thread's
#: involuntary context switches are read as often.
SPIN_PROBE_EVERY = 16
#: Preemptions within those calls that mean the CPU is contended: no spinning for the next
#: SPIN_CONTENDED_CALLS calls (then probed again).
SPIN_PREEMPTIONS = 2
SPIN_CONTENDED_CALLS = 1024
try:
    import resource
except ImportError:  # not a Unix: no preemption count, spinning judged by its hits only
    _rusage = None
else:
    _rusage = resource.getrusage
    _RUSAGE_WHO = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)
_SPIN_SCORE_MAX = 8   # spin while score >= 0: +1 a hit, -_SPIN_MISS_COST a miss (>80 % hits)
_SPIN_MISS_COST = 4
#: The signing state file is rewritten at most this often, s (and on arm and close).
SIGNING_SAVE_PERIOD_S = 1.0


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


class BoundedTable(OrderedDict):
    """A dict with a fixed number of entries; setting a new key evicts the least recently
    used one. ``touch`` marks a key as used."""

    def __init__(self, cap: int) -> None:
        super().__init__()
        self.cap = int(cap)
        self.evicted = 0

    def __setitem__(self, key: Any, value: Any) -> None:
        if key in self:
            self.move_to_end(key)
        super().__setitem__(key, value)
        while len(self) > self.cap:
            self.popitem(last=False)
            self.evicted += 1

    def touch(self, key: Any) -> None:
        """Mark ``key`` as the most recently used."""
        self.move_to_end(key)


class SigningState:
    """Key, outgoing timestamp and accepted-stream timestamps of one signing link.

    The MAVLink signing spec asks a system to keep its last timestamp across restarts. With
    ``state_file`` this state (this side's outgoing timestamp and the last timestamp accepted
    from every stream) is loaded at start and saved on :meth:`save` (the connection calls it
    at most once a second, on arm and on close), so traffic captured before a restart cannot
    be replayed into the restarted side: the saved timestamps are the floor.

    Parameters
    ----------
    key
        32-byte secret key.
    link_id
        This side's signing link id.
    state_file
        JSON file for the persisted timestamps (None: kept in memory only).
    """

    def __init__(self, key: bytes, link_id: int, state_file: Path | None = None) -> None:
        if len(key) != 32:
            raise SigningError("a MAVLink signing key is 32 bytes")
        self.key = bytes(key)
        self.link_id = int(link_id)
        self.state_file = state_file
        self.streams: BoundedTable = BoundedTable(MAX_STREAMS)  # (link, sys, comp) -> ts
        self.tx_floor = 0
        self._saved_at = 0.0
        self._dirty = False
        if state_file is not None:
            self._load(state_file)

    @classmethod
    def beside(cls, key_file: str | os.PathLike[str], link_id: int) -> SigningState:
        """The signing state of ``key_file`` for ``link_id``, persisted beside the key as
        ``<key_file>.link<N>.json``."""
        p = Path(key_file)
        return cls(load_signing_key(p), link_id, p.with_name(f"{p.name}.link{link_id}.json"))

    def verify(self, frame: bytes | bytearray) -> bool:
        """True if ``frame`` (a whole MAVLink 2 frame) is signed with the key and newer than
        its stream's last accepted timestamp; only then is the stream's timestamp advanced."""
        if len(frame) < 12 + _SIGNATURE_LEN or not frame[2] & 1:
            return False
        sig = frame[-_SIGNATURE_LEN:]
        if hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6] != sig[7:]:
            return False
        ts = int.from_bytes(sig[1:7], "little")
        stream = (sig[0], frame[5], frame[6])
        last = self.streams.get(stream)
        if last is None:
            if ts < signing_timestamp_now() - SIGNING_WINDOW:
                return False
        elif ts <= last:
            return False
        self.streams[stream] = ts
        self._dirty = True
        return True

    def next_tx(self, current: int) -> int:
        """This side's outgoing timestamp: never behind the wall clock nor the saved floor."""
        return max(current, self.tx_floor, signing_timestamp_now())

    def save(self, tx_timestamp: int, force: bool = False) -> None:
        """Write the state file (rate-limited unless ``force``)."""
        if self.state_file is None:
            return
        now = time.monotonic()
        if not force and (not self._dirty or now - self._saved_at < SIGNING_SAVE_PERIOD_S):
            return
        doc = {"link_id": self.link_id, "tx_timestamp": int(tx_timestamp),
               "streams": {f"{k[0]}:{k[1]}:{k[2]}": v for k, v in self.streams.items()}}
        tmp = self.state_file.with_name(self.state_file.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f)
            os.replace(tmp, self.state_file)
        except OSError as exc:
            log.warning("cannot save signing state %s: %s", self.state_file, exc)
            return
        self._saved_at, self._dirty = now, False

    def _load(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            raise SigningError(f"signing state file {str(path)!r} is unreadable ({exc}); "
                               "delete it only if no captured traffic can be replayed") from None
        self.tx_floor = int(doc.get("tx_timestamp", 0)) + 1
        for k, v in dict(doc.get("streams", {})).items():
            link, sysid, comp = (int(x) for x in k.split(":"))
            self.streams[(link, sysid, comp)] = int(v)


@dataclass
class LinkStats:
    """Counters of one connection (all since open). Every dict here is bounded."""

    rx_packets: int = 0
    tx_packets: int = 0
    bad_data: int = 0            #: bytes/frames that failed to parse (CRC, length, prefix)
    rejected_signature: int = 0  #: unsigned, wrongly signed or replayed frames
    #: frames dropped unread by a source's frame budget (a datagram of the priority peer's
    #: others, dropped whole while their shared budget is empty, counts once)
    rate_limited: int = 0
    unknown_id: int = 0          #: frames with a message id outside the dialect
    by_type: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain counters for JSON reports."""
        return {"rx_packets": self.rx_packets, "tx_packets": self.tx_packets,
                "bad_data": self.bad_data, "rejected_signature": self.rejected_signature,
                "rate_limited": self.rate_limited, "unknown_id": self.unknown_id}


@dataclass(frozen=True)
class LinkUri:
    """A parsed MAVLink URI."""

    kind: str          # "udpin" | "udpout" | "tcp" | "tcpin" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @property
    def listens(self) -> bool:
        """True for transports that bind a local address others reach."""
        return self.kind in ("udpin", "tcpin")


def parse_uri(uri: str) -> LinkUri:
    """Parse a MAVLink URI (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``, serial device).

    Raises
    ------
    RigError
        The URI is malformed.
    """
    for kind in ("udpin", "udpout", "udp", "tcpin", "tcp"):
        if uri.startswith(kind + ":"):
            rest = uri[len(kind) + 1:]
            host, sep, port = rest.rpartition(":")
            if not sep or not port.isdigit() or not host or int(port) > 65535:
                raise RigError(f"bad MAVLink URI {uri!r}: expected {kind}:HOST:PORT")
            return LinkUri("udpin" if kind == "udp" else kind, host, int(port))
    dev = uri[len("serial:"):] if uri.startswith("serial:") else uri
    if dev.startswith("/dev/") or dev.upper().startswith("COM"):
        for sep in (",", ":"):
            base, s, baud = dev.rpartition(sep)
            if s and baud.isdigit():
                return LinkUri("serial", device=base, baud=int(baud))
        return LinkUri("serial", device=dev)
    raise RigError(f"unsupported MAVLink URI {uri!r}: expected udpin:HOST:PORT, "
                   "udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device")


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


def _resolve(uri: str, host: str, port: int) -> tuple[str, int]:
    try:
        return socket.gethostbyname(host), port
    except OSError as exc:
        raise LinkLost(f"{uri}: cannot resolve {host!r}: {exc}") from None


#: Linux delivers a datagram to the socket bound to its port that is *connected* to its
#: sender before any unconnected one (SO_REUSEPORT, same user only): the priority peer
#: then gets a socket and a receive buffer of its own, which no flood reaches.
_OWNER_SOCKET = sys.platform.startswith("linux") and hasattr(socket, "SO_REUSEPORT")


class _UdpIn:
    datagram = True

    def __init__(self, uri: str, u: LinkUri) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.uri = uri
        #: the priority peer's own connected socket (None: none, or not on this OS)
        self.owner_sock: socket.socket | None = None
        self.owner: Address = None
        if _OWNER_SOCKET:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        try:
            self.sock.bind(_resolve(uri, u.host, u.port))
        except OSError as exc:
            self.sock.close()
            raise LinkLost(f"{uri}: cannot bind: {exc.strerror}") from None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def filenos(self) -> list[Any]:
        """The sockets to wait on: the shared one and the priority peer's."""
        return [self.sock] if self.owner_sock is None else [self.owner_sock, self.sock]

    def prioritise(self, addr: Address) -> None:
        """Give ``addr`` (None: nobody) a connected socket of its own on the bound port
        (Linux), so that its datagrams bypass the shared receive buffer that a flood from
        other sockets fills, and are read first. Its datagrams that arrived before stay in
        the shared socket and are read from there."""
        if addr == self.owner:
            return
        if self.owner_sock is not None:
            self.owner_sock.close()
            self.owner_sock = None
        self.owner = addr
        if addr is None or not _OWNER_SOCKET:
            return
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(self.sock.getsockname())
            s.connect(addr)
        except OSError as exc:  # not fatal: the owner's frames come through the shared one
            log.warning("%s: no socket of its own for the owner %s: %s", self.uri, addr,
                        exc.strerror)
            s.close()
            return
        s.setblocking(False)
        self.owner_sock = s

    def local(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def send(self, data: bytes, addr: Address) -> None:
        if addr is None:
            return
        try:
            self.sock.sendto(data, addr)
        except OSError as exc:  # ECONNREFUSED from a previous ICMP, full buffer: a loss
            if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                raise LinkLost(f"send to {addr} failed: {exc.strerror}") from None

    def recv(self) -> list[tuple[bytes, Address]]:
        out: list[tuple[bytes, Address]] = []
        own = self.owner_sock
        if own is not None:   # the priority peer first, whatever waits in the shared one
            owner = self.owner
            for _ in range(MAX_DATAGRAMS_PER_POLL):
                try:
                    out.append((own.recv(_MAX_DATAGRAM), owner))
                except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                    break
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            out.append((data, addr))
        return out

    def close(self) -> None:
        self.prioritise(None)
        self.sock.close()


class _UdpOut(_UdpIn):
    def __init__(self, uri: str, u: LinkUri) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.remote = _resolve(uri, u.host, u.port)
        # connected: the kernel picks the local address on the route to the peer, and
        # delivers datagrams from that peer only
        self.sock.connect(self.remote)
        self.sock.setblocking(False)
        self.refused = 0
        self.owner_sock = None   # connected already: nothing but its peer reaches it
        self.owner = None

    def prioritise(self, addr: Address) -> None:
        """Nothing to do: the socket is connected to its one peer."""

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.send(data)
        except OSError as exc:
            if exc.errno == errno.ECONNREFUSED:
                self.refused += 1
            elif exc.errno not in (errno.EAGAIN, errno.ENOBUFS):
                raise LinkLost(f"send to {self.remote} failed: {exc.strerror}") from None

    def recv(self) -> list[tuple[bytes, Address]]:
        out: list[tuple[bytes, Address]] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data = self.sock.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # nobody listens there (yet)
                self.refused += 1
                continue
            out.append((data, self.remote))
        return out


class _TcpClient:
    datagram = False

    def __init__(self, uri: str, u: LinkUri) -> None:
        self.remote = (u.host, u.port)
        try:
            self.sock = socket.create_connection(self.remote, timeout=5.0)
        except OSError as exc:
            raise LinkLost(f"{uri}: cannot connect: {exc.strerror or exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.uri = uri

    def fileno(self) -> int:
        return self.sock.fileno()

    def local(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.setblocking(True)
            self.sock.settimeout(1.0)
            self.sock.sendall(data)
        except OSError as exc:
            raise LinkLost(f"{self.uri}: tcp send failed: {exc}") from None
        finally:
            self.sock.setblocking(False)

    def recv(self) -> list[tuple[bytes, Address]]:
        try:
            data = self.sock.recv(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            raise LinkLost(f"{self.uri}: tcp receive failed: {exc}") from None
        if not data:
            raise LinkLost(f"{self.uri}: the peer closed the tcp connection")
        return [(data, self.remote)]

    def close(self) -> None:
        self.sock.close()


class _TcpServer:
    """Listening TCP socket with any number of clients; a client's address is its peer
    name, so sessions bind to a connection as they bind to a UDP endpoint."""

    datagram = False

    def __init__(self, uri: str, u: LinkUri) -> None:
        self.uri = uri
        self.lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.lsock.bind(_resolve(uri, u.host, u.port))
        except OSError as exc:
            self.lsock.close()
            raise LinkLost(f"{uri}: cannot bind: {exc.strerror}") from None
        self.lsock.listen(8)
        self.lsock.setblocking(False)
        self.clients: dict[Address, socket.socket] = {}
        #: clients whose connection closed (or failed) since the last take_closed()
        self.closed: list[Address] = []

    def fileno(self) -> int:
        return self.lsock.fileno()

    def filenos(self) -> list[Any]:
        return [self.lsock, *self.clients.values()]

    def local(self) -> tuple[str, int]:
        return self.lsock.getsockname()[:2]

    def send(self, data: bytes, addr: Address) -> None:
        for a in (list(self.clients) if addr is None else [addr]):
            s = self.clients.get(a)
            if s is None:
                continue
            try:
                s.setblocking(True)
                s.settimeout(0.5)
                s.sendall(data)
                s.setblocking(False)
            except OSError:
                self._drop(a)

    def recv(self) -> list[tuple[bytes, Address]]:
        while len(self.clients) < MAX_SOURCES:
            try:
                s, addr = self.lsock.accept()
            except (BlockingIOError, InterruptedError):
                break
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.setblocking(False)
            self.clients[addr] = s
        out: list[tuple[bytes, Address]] = []
        for addr, s in list(self.clients.items()):
            try:
                data = s.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop(addr)
                continue
            if not data:
                self._drop(addr)
                continue
            out.append((data, addr))
        return out

    def _drop(self, addr: Address) -> None:
        s = self.clients.pop(addr, None)
        if s is not None:
            s.close()
            if len(self.closed) < MAX_SOURCES:
                self.closed.append(addr)

    def close(self) -> None:
        for a in list(self.clients):
            self._drop(a)
        self.lsock.close()


class _Serial:
    datagram = False

    def __init__(self, uri: str, u: LinkUri) -> None:
        try:
            import serial  # optional: pyserial (the 'serial' extra)
        except ModuleNotFoundError:
            raise RigError(f"{uri}: serial MAVLink rigs need pyserial "
                           "(pip install 'heli2dof[serial]')") from None
        self.device = u.device
        self.baud = u.baud
        try:
            self.port = serial.Serial(u.device, u.baud, timeout=0, write_timeout=1.0)
        except (OSError, serial.SerialException) as exc:
            raise LinkLost(f"{uri}: cannot open the serial device: {exc}") from None
        self.uri = uri

    def fileno(self) -> int:
        return int(self.port.fileno())

    def local(self) -> tuple[str, int]:
        return (self.device, self.baud)

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.port.write(data)
        except OSError as exc:  # pyserial's SerialException (and its timeout) is an OSError
            raise LinkLost(f"{self.uri}: serial write failed: {exc}") from None

    def recv(self) -> list[tuple[bytes, Address]]:
        try:
            n = self.port.in_waiting
            return [(self.port.read(n), self.device)] if n else []
        except OSError as exc:
            raise LinkLost(f"{self.uri}: serial read failed: {exc}") from None

    def close(self) -> None:
        self.port.close()


_TRANSPORTS = {"udpin": _UdpIn, "udpout": _UdpOut, "tcp": _TcpClient, "tcpin": _TcpServer,
               "serial": _Serial}


class _Budget:
    """Token bucket of one source (frames)."""

    __slots__ = ("tokens", "t", "rate")

    def __init__(self, now: float, rate: float = RATE_LIMIT_FPS) -> None:
        self.rate = rate
        self.tokens = rate * 0.1
        self.t = now

    def has(self, now: float, rate: float) -> bool:
        """Refill at ``rate`` (frames/s) for the time since the last call (a 0.1 s burst at
        most); True if a frame is left."""
        self.rate = rate
        self.tokens = min(rate * 0.1, self.tokens + (now - self.t) * rate)
        self.t = now
        return self.tokens >= 1.0

    def spend(self, now: float, rate: float) -> bool:
        """Refill as :meth:`has` does, then take one frame if there is one."""
        if not self.has(now, rate):
            return False
        self.tokens -= 1.0
        return True


class MavConnection:
    """One MAVLink 2 connection: a transport plus its own codec and signing state.

    Parameters
    ----------
    uri
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` or
        a serial device.
    system_id, component_id
        This side's MAVLink identity.
    signing
        Signing state (key, link id, persisted timestamps): sign everything sent, accept
        only correctly signed, fresh frames.
    allow_remote
        Permit a listening transport (``udpin``, ``tcpin``) on a non-loopback address.

    Raises
    ------
    RigError
        A non-loopback listening address without ``allow_remote``.
    LinkLost
        The transport cannot be opened.
    """

    def __init__(self, uri: str, *, system_id: int, component_id: int,
                 signing: SigningState | None = None, allow_remote: bool = False) -> None:
        self.uri = uri
        self.spec = parse_uri(uri)
        if self.spec.listens and not allow_remote and not is_loopback(self.spec.host):
            raise RigError(f"{uri}: refusing to bind the non-loopback address "
                           f"{self.spec.host!r} without --allow-remote")
        self.transport = _TRANSPORTS[self.spec.kind](uri, self.spec)
        self.mav = mavlink2.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self._framer = Framer(self.mav)
        self._parser = mavlink2.MAVLink(None)  # decodes frames already cut and verified
        self.stats = LinkStats()
        self.signing = signing
        self.signed = signing is not None
        self._out: list[bytes] | None = None
        self._streams: dict[Address, bytearray] = {}
        self._budgets: BoundedTable = BoundedTable(MAX_SOURCES)
        self._priority: Address = None
        self._others = _Budget(time.monotonic(), OTHERS_LIMIT_FPS)
        self._spin_score = 0
        self._spin_calls = 0
        self._spin_off_until = 0   # no spinning before this call (the CPU is contended)
        self._nivcsw = 0
        if signing is not None:
            s = self.mav.signing
            s.secret_key = signing.key
            s.sign_outgoing = True
            s.link_id = signing.link_id
            s.timestamp = signing.next_tx(0)

    @property
    def priority(self) -> Address:
        """The peer whose frames skip the shared budget of the others (None: no such peer,
        every source has its own budget only); over UDP on Linux it also gets a socket of
        its own (:meth:`_UdpIn.prioritise`)."""
        return self._priority

    @priority.setter
    def priority(self, addr: Address) -> None:
        self._priority = addr
        prioritise = getattr(self.transport, "prioritise", None)
        if prioritise is not None:
            prioritise(addr)

    # pymavlink writes packed frames through this "file" interface
    def write(self, buf: bytes) -> None:
        """Collect one packed frame (pymavlink's file API)."""
        if self._out is not None:
            self._out.append(bytes(buf))

    def fileno(self) -> int:
        """The transport's file descriptor (for ``select``)."""
        return self.transport.fileno()

    @property
    def local_address(self) -> tuple[Any, Any]:
        """The transport's local (host, port) or (device, baud)."""
        return self.transport.local()

    def pack(self, msgs: list[Any]) -> bytes:
        """Pack (and sign) ``msgs`` into one buffer, advancing the sequence numbers."""
        if self.signed:
            s = self.mav.signing
            s.timestamp = self.signing.next_tx(s.timestamp)
        self._out = []
        try:
            for m in msgs:
                self.mav.send(m)
            return b"".join(self._out)
        finally:
            self._out = None

    def framer(self) -> Framer:
        """The hand-written framer of the per-step messages (:mod:`twin.hal.mavlink_wire`),
        its signing timestamp brought up to the clock as :meth:`pack` does: call it once per
        datagram."""
        if self.signed:
            s = self.mav.signing
            s.timestamp = self.signing.next_tx(s.timestamp)
        return self._framer

    def send(self, msg: Any, to: Address = None) -> None:
        """Pack ``msg`` and send it to ``to`` (default: the transport's own peer)."""
        self.send_raw(self.pack([msg]), to)

    def send_many(self, msgs: list[Any], to: Address = None) -> None:
        """Pack ``msgs`` into one datagram (one write on streams) and send it to ``to``."""
        self.send_raw(self.pack(msgs), to)

    def send_raw(self, data: bytes, to: Address = None) -> None:
        """Send bytes already packed by :meth:`pack`."""
        self.transport.send(data, to)
        self.stats.tx_packets += 1

    def take_closed(self) -> list[Address]:
        """The peers whose stream connection closed since the last call (a TCP client that
        hung up or failed; datagram and serial transports have none)."""
        closed = getattr(self.transport, "closed", None)
        if not closed:
            return []
        out = list(closed)
        closed.clear()
        return out

    def save_signing(self, force: bool = False) -> None:
        """Persist the signing timestamps (rate-limited unless ``force``)."""
        if self.signing is not None:
            self.signing.save(self.mav.signing.timestamp, force)

    def poll(self, timeout: float = 0.0, spin: float = 0.0) -> list[tuple[Any, Address]]:
        """Messages received within ``timeout`` s (returns early once data arrived).

        With ``spin`` > 0 the transport is first read without blocking for up to that long
        (s) before ``select`` waits for the rest: an answer expected within microseconds
        (lockstep) then costs no sleep and wake-up of the process. Spinning is adaptive: it
        stops while it does not pay (the data keeps arriving after the window, as on a
        loaded machine where the peer waits for a core) and is probed again every
        :data:`SPIN_PROBE_EVERY` calls.

        Frames over a source's budget, failing the signing checks, or unparseable are
        counted and dropped; messages carry ``_link_id`` when signed.
        """
        recv = self.transport.recv
        received = None
        if spin > 0.0 and timeout > 0.0:
            calls = self._spin_calls = self._spin_calls + 1
            if calls % SPIN_PROBE_EVERY == 0 and _rusage is not None:
                self._check_contention(calls)
            if calls >= self._spin_off_until and (
                    self._spin_score >= 0 or calls % SPIN_PROBE_EVERY == 0):
                clock = time.perf_counter
                t0 = clock()
                t_end = t0 + min(spin, timeout)
                while not received and clock() < t_end:
                    received = recv()
                if received:
                    self._spin_score = min(self._spin_score + 1, _SPIN_SCORE_MAX)
                else:
                    self._spin_score = max(self._spin_score - _SPIN_MISS_COST,
                                           -_SPIN_SCORE_MAX)
                timeout -= clock() - t0
        if not received:
            if timeout > 0.0:
                try:
                    fds = getattr(self.transport, "filenos", None)
                    ready, _, _ = select.select(fds() if fds else [self.transport], [], [],
                                                timeout)
                except (OSError, ValueError):
                    return []
                if not ready:
                    return []
            received = recv()
        out: list[tuple[Any, Address]] = []
        datagram = self.transport.datagram
        prio = self.priority
        for data, addr in received:
            if datagram:
                if prio is not None and addr != prio and not self._others_left():
                    self.stats.rate_limited += 1   # the whole datagram, unread and uncopied
                    continue
                self._frames(bytearray(data), addr, out)
            else:
                buf = self._streams.setdefault(addr, bytearray())
                buf += data
                rest = self._frames(buf, addr, out)
                self._streams[addr] = buf[rest:]
                if len(self._streams) > MAX_SOURCES:
                    self._streams.pop(next(iter(self._streams)))
        self.save_signing()
        return out

    def _check_contention(self, calls: int) -> None:
        """Stop spinning for :data:`SPIN_CONTENDED_CALLS` calls once this thread was
        preempted (involuntary context switches, :func:`resource.getrusage`) at least
        :data:`SPIN_PREEMPTIONS` times within the last :data:`SPIN_PROBE_EVERY` calls: the
        CPU is contended, and a spinning process then holds the core its peer waits for,
        and loses the scheduler's preference for a waking sleeper."""
        n = _rusage(_RUSAGE_WHO).ru_nivcsw
        if n - self._nivcsw >= SPIN_PREEMPTIONS:
            self._spin_off_until = calls + SPIN_CONTENDED_CALLS
        self._nivcsw = n

    def _frames(self, buf: bytearray, addr: Address, out: list[tuple[Any, Address]]) -> int:
        """Cut ``buf`` into frames, check and decode them into ``out``; returns the index
        of the first byte not consumed (an incomplete frame at the end of a stream)."""
        i, n = 0, len(buf)
        stats = self.stats
        signing = self.signing
        while i < n:
            magic = buf[i]
            if magic != _MAGIC_V2 and magic != _MAGIC_V1:
                j1, j2 = buf.find(b"\xfd", i), buf.find(b"\xfe", i)
                j = min(x for x in (j1, j2, n) if x >= 0)
                stats.bad_data += 1
                i = j
                continue
            if magic == _MAGIC_V2:
                if n - i < 10:
                    break
                length = 12 + buf[i + 1] + (_SIGNATURE_LEN if buf[i + 2] & 1 else 0)
                if buf[i + 2] & 0xFE:  # unknown incompatibility flag: not a frame
                    stats.bad_data += 1
                    i += 1
                    continue
            else:
                if n - i < 6:
                    break
                length = 8 + buf[i + 1]
            if n - i < length:
                break
            if not self._admit(addr):   # before the copy: a flood's frames cost little
                stats.rate_limited += 1
                i += length
                continue
            frame = buf[i:i + length]
            if signing is not None and (magic != _MAGIC_V2 or not signing.verify(frame)):
                stats.rejected_signature += 1
                i += length
                continue
            msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16) if magic == _MAGIC_V2 else -1
            if msgid in CRC_EXTRA:  # a per-step message: the hand-written decoder
                msg = decode(frame, msgid)
                if msg is None:
                    stats.bad_data += 1
                    i += 1
                    continue
            else:
                try:
                    msg = self._parser.decode(frame)
                except mavlink2.MAVError:
                    stats.bad_data += 1
                    i += 1  # resynchronise on the next magic byte
                    continue
            i += length
            if isinstance(msg, mavlink2.MAVLink_unknown):
                stats.unknown_id += 1
                continue
            if signing is not None:
                msg._link_id = frame[-_SIGNATURE_LEN]
            name = msg.get_type()
            stats.rx_packets += 1
            by = stats.by_type
            if name in by:
                by[name] += 1
            elif len(by) < MAX_TYPES:
                by[name] = 1
            out.append((msg, addr))
        return i

    def _admit(self, addr: Address) -> bool:
        """Spend one frame of ``addr``'s budget (and, unless ``addr`` is the priority peer
        while one is set, of the others' shared budget); False if one is exhausted."""
        now = time.monotonic()
        prio = self.priority
        mine = prio is not None and addr == prio
        rate = RATE_LIMIT_FPS if mine else SOURCE_LIMIT_FPS
        b = self._budgets.get(addr)
        if b is None:
            b = self._budgets[addr] = _Budget(now, rate)
        else:
            self._budgets.touch(addr)
        if not b.spend(now, rate):
            return False
        if prio is None or mine:
            return True
        return self._others.spend(now, OTHERS_LIMIT_FPS)

    def _others_left(self) -> bool:
        """True if the others' shared budget holds a frame now (refilled, nothing spent):
        a datagram of theirs is dropped whole, before its frames are cut, while it is
        empty."""
        return self._others.has(time.monotonic(), OTHERS_LIMIT_FPS)

    def close(self) -> None:
        """Save the signing state and release the transport."""
        try:
            self.save_signing(force=True)
        finally:
            self.transport.close()
