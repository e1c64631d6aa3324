"""The transports, chosen by URI like ``mavutil.mavlink_connection``: small socket wrappers
with one interface (``fileno``, ``local``, ``send(data, addr)``, ``recv() -> [(bytes,
addr)]``, ``close``; a datagram transport also ``filenos`` and ``prioritise``).

- ``udpin:HOST:PORT``: bind, answer whoever writes (:class:`UdpIn`); over Linux the
  priority peer gets a connected socket of its own on the same port;
- ``udpout:HOST:PORT``: a connected socket, the kernel drops datagrams from anyone but the
  peer (:class:`UdpOut`);
- ``tcp:HOST:PORT``: connect (:class:`TcpClient`); ``tcpin:HOST:PORT``: listen, many
  clients (:class:`TcpServer`, which reports the clients that hung up);
- serial devices (``/dev/ttyUSB0[:BAUD]``, :class:`SerialPort`; needs ``pyserial``, the
  ``serial`` extra).

Every read is bounded (:data:`MAX_DATAGRAMS_PER_POLL`), so a flood cannot hold the caller.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import math
import socket
import struct
import sys
import time
from dataclasses import dataclass
from typing import Any

from twin.hal.base import LinkLost, RigError

__all__ = ["Address", "LinkUri", "parse_uri", "is_loopback", "open_transport", "UdpIn",
           "UdpOut", "TcpClient", "TcpServer", "SerialPort", "TRANSPORTS", "MAX_SOURCES",
           "MAX_DATAGRAMS_PER_POLL", "MAX_PENDING_BYTES"]

log = logging.getLogger(__name__)

Address = Any  #: a transport peer address (``(host, port)`` for UDP and TCP, a name else)

_MAX_DATAGRAM = 65535
#: Sources (and TCP clients) remembered at most (LRU eviction beyond).
MAX_SOURCES = 256
#: Datagrams read per poll and socket at most (the rest waits for the next poll: a flood
#: cannot hold the caller's loop).
MAX_DATAGRAMS_PER_POLL = 512
#: Bytes a TCP client may leave unread before the rig closes it (a lockstep sample is
#: about 250 bytes; a real-time stream at 1 kHz 250 kB/s, after the kernel's own buffers).
MAX_PENDING_BYTES = 1 << 18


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
            if not sep or not port.isdigit() or not host:
                raise RigError(f"bad MAVLink URI {uri!r}: expected {kind}:HOST:PORT")
            if int(port) > 65535:
                raise RigError(f"bad MAVLink URI {uri!r}: port {int(port)} is out of range "
                               "(1-65535; 0 lets the system choose one to listen on)")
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


def _free_address(addr: tuple[str, int]) -> tuple[str, int]:
    """``addr`` if no socket holds it (port 0: the free port the kernel picks), from a bind
    without SO_REUSEPORT, released at once.

    Raises
    ------
    OSError
        The port is in use (EADDRINUSE), whoever holds it.
    """
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(addr)
        return probe.getsockname()[:2]
    finally:
        probe.close()


class UdpIn:
    datagram = True

    def __init__(self, uri: str, u: LinkUri) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.uri = uri
        self._buf = bytearray(_MAX_DATAGRAM)   # every read lands here: no per-read buffer
        #: the priority peer's own connected socket (None: none, or not on this OS)
        self.owner_sock: socket.socket | None = None
        self.owner: Address = None
        addr = _resolve(uri, u.host, u.port)
        try:
            if _OWNER_SOCKET:
                # SO_REUSEPORT (for the owner's socket, beside this one) would also let a
                # second rig or host of this user bind the port in use and share its
                # datagrams at random: first a plain bind, which fails on a port in use
                addr = _free_address(addr)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self.sock.bind(addr)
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

    def recv(self, first: bool = False) -> list[tuple[bytearray, Address]]:
        """The datagrams waiting (at most :data:`MAX_DATAGRAMS_PER_POLL` per socket), the
        priority peer's first. ``first``: return as soon as the priority peer's socket gave
        one (lockstep: its one datagram answers a step; the rest is read by the next call,
        and a read that finds nothing costs a system call and an exception)."""
        out: list[tuple[bytearray, Address]] = []
        buf = self._buf
        own = self.owner_sock
        if own is not None:   # the priority peer first, whatever waits in the shared one
            owner = self.owner
            for _ in range(MAX_DATAGRAMS_PER_POLL):
                try:
                    n = own.recv_into(buf)
                except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                    break
                out.append((buf[:n], owner))
                if first:
                    return out
        sock = self.sock
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                n, addr = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            out.append((buf[:n], addr))
        return out

    def close(self) -> None:
        self.prioritise(None)
        self.sock.close()


#: A blocking read bounded by the kernel (SO_RCVTIMEO) on a socket read elsewhere with
#: MSG_DONTWAIT: one system call to wait for a datagram and read it (Linux).
_KERNEL_TIMED_READ = (sys.platform.startswith("linux") and hasattr(socket, "MSG_DONTWAIT")
                      and hasattr(socket, "SO_RCVTIMEO"))


class UdpOut(UdpIn):
    def __init__(self, uri: str, u: LinkUri) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._buf = bytearray(_MAX_DATAGRAM)
        self.remote = _resolve(uri, u.host, u.port)
        # connected: the kernel picks the local address on the route to the peer, and
        # delivers datagrams from that peer only
        self.sock.connect(self.remote)
        self.refused = 0
        self.owner_sock = None   # connected already: nothing but its peer reaches it
        self.owner = None
        self._timeout_ms = -1
        if _KERNEL_TIMED_READ:
            # blocking, every other read and send with MSG_DONTWAIT: recv_wait blocks
            self.sock.setblocking(True)
            self._dontwait = socket.MSG_DONTWAIT
        else:
            self.sock.setblocking(False)
            self._dontwait = 0
            self.recv_wait = None

    def prioritise(self, addr: Address) -> None:
        """Nothing to do: the socket is connected to its one peer."""

    def recv_wait(self, timeout: float, first: bool = False
                  ) -> list[tuple[bytearray, Address]]:
        """Wait up to ``timeout`` s (whole milliseconds, rounded up, as ``poll`` counts
        them) for a datagram and read it in the same system call (a blocking read that the
        kernel ends at SO_RCVTIMEO, set again only when the milliseconds change); then as
        :meth:`recv`. Empty if none came (or the peer's port refused)."""
        ms = max(1, math.ceil(timeout * 1e3))
        sock = self.sock
        if ms != self._timeout_ms:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                            struct.pack("@ll", ms // 1000, (ms % 1000) * 1000))
            self._timeout_ms = ms
        buf = self._buf
        try:
            n = sock.recv_into(buf)
        except (BlockingIOError, InterruptedError):
            return []
        except ConnectionRefusedError:  # nobody listens there (yet)
            self.refused += 1
            return []
        except OSError:
            if sock.fileno() == -1:     # closed under us: nothing to wait on
                return []
            raise
        out = [(buf[:n], self.remote)]
        if not first:
            out.extend(self.recv())
        return out

    def send(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.send(data, self._dontwait)
        except OSError as exc:
            if exc.errno == errno.ECONNREFUSED:
                self.refused += 1
            elif exc.errno not in (errno.EAGAIN, errno.ENOBUFS):
                raise LinkLost(f"send to {self.remote} failed: {exc.strerror}") from None

    def recv(self, first: bool = False) -> list[tuple[bytearray, Address]]:
        """The datagrams waiting (at most :data:`MAX_DATAGRAMS_PER_POLL`); ``first``: only
        the first (as :meth:`UdpIn.recv`: the socket is connected to its one peer)."""
        out: list[tuple[bytearray, Address]] = []
        buf, sock, remote, flags = self._buf, self.sock, self.remote, self._dontwait
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                n = sock.recv_into(buf, 0, flags)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # nobody listens there (yet)
                self.refused += 1
                continue
            out.append((buf[:n], remote))
            if first:
                break
        return out


class TcpClient:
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

    def recv(self, first: bool = False) -> list[tuple[bytes, Address]]:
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


class TcpServer:
    """Listening TCP socket with any number of clients; a client's address is its peer
    name, so sessions bind to a connection as they bind to a UDP endpoint.

    No client can hold the serving loop or lock the others out: at most
    :data:`MAX_SOURCES` clients are kept, and a connection beyond them makes room by
    closing the least recently heard client that is not the priority peer (the session
    owner), so the listening socket never stays readable unread; sends never block: what a
    client's socket does not take at once waits in its own buffer, and a client that lets
    more than :data:`MAX_PENDING_BYTES` pile up (it does not read) is closed.
    """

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
        #: when each client was last heard from (accepted, or data read), monotonic s
        self.heard: dict[Address, float] = {}
        #: bytes a client's socket did not take yet, by client
        self.pending: dict[Address, bytearray] = {}
        #: clients whose connection closed (or failed) since the last take_closed()
        self.closed: list[Address] = []
        #: clients closed to make room for a new one, or for not reading
        self.evicted = 0
        self.owner: Address = None

    def fileno(self) -> int:
        return self.lsock.fileno()

    def filenos(self) -> list[Any]:
        return [self.lsock, *self.clients.values()]

    def local(self) -> tuple[str, int]:
        return self.lsock.getsockname()[:2]

    def prioritise(self, addr: Address) -> None:
        """``addr`` (None: nobody) is never closed to make room for a new client."""
        self.owner = addr

    def send(self, data: bytes, addr: Address) -> None:
        for a in (list(self.clients) if addr is None else [addr]):
            s = self.clients.get(a)
            if s is None:
                continue
            buf = self.pending.get(a)
            if buf is not None:   # behind what waits: in order
                buf += data
                self._flush(a, s)
                continue
            try:
                n = s.send(data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError:
                self._drop(a)
                continue
            if n < len(data):
                self.pending[a] = bytearray(data[n:])
                self._flush(a, s)

    def _flush(self, addr: Address, s: socket.socket) -> None:
        """Send what waits for ``addr`` as far as its socket takes it; close a client
        that lets more than :data:`MAX_PENDING_BYTES` wait (it does not read)."""
        buf = self.pending[addr]
        try:
            n = s.send(buf)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop(addr)
            return
        del buf[:n]
        if not buf:
            del self.pending[addr]
        elif len(buf) > MAX_PENDING_BYTES:
            log.warning("%s: closing client %s: %d bytes unread", self.uri, addr, len(buf))
            self.evicted += 1
            self._drop(addr)

    def recv(self, first: bool = False) -> list[tuple[bytes, Address]]:
        for _ in range(MAX_SOURCES):
            try:
                s, addr = self.lsock.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:   # the connection failed before it was accepted (ECONNABORTED)
                continue
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.setblocking(False)
            if len(self.clients) >= MAX_SOURCES:
                self._make_room()
            self.clients[addr] = s
            self.heard[addr] = time.monotonic()
        owner = self.owner
        if owner in self.pending:   # the owner's sample waiting: sent as soon as it can be
            self._flush(owner, self.clients[owner])   # (the others' with their next send)
        out: list[tuple[bytes, Address]] = []
        now = None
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
            if now is None:
                now = time.monotonic()
            self.heard[addr] = now
            out.append((data, addr))
        return out

    def _make_room(self) -> None:
        """Close the least recently heard client that is not the priority peer."""
        others = [a for a in self.clients if a != self.owner]
        if others:
            a = min(others, key=lambda c: self.heard.get(c, 0.0))
            log.warning("%s: %d clients: closing the least recently heard, %s",
                        self.uri, len(self.clients), a)
            self.evicted += 1
            self._drop(a)

    def _drop(self, addr: Address) -> None:
        self.pending.pop(addr, None)
        self.heard.pop(addr, None)
        s = self.clients.pop(addr, None)
        if s is not None:
            s.close()
            if len(self.closed) < MAX_SOURCES:
                self.closed.append(addr)

    def close(self) -> None:
        for a in list(self.clients):
            self._drop(a)
        self.lsock.close()


class SerialPort:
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

    def recv(self, first: bool = False) -> list[tuple[bytes, Address]]:
        try:
            n = self.port.in_waiting
            return [(self.port.read(n), self.device)] if n else []
        except OSError as exc:
            raise LinkLost(f"{self.uri}: serial read failed: {exc}") from None

    def close(self) -> None:
        self.port.close()


TRANSPORTS = {"udpin": UdpIn, "udpout": UdpOut, "tcp": TcpClient, "tcpin": TcpServer,
               "serial": SerialPort}


def open_transport(uri: str, spec: LinkUri) -> Any:
    """The transport of ``spec`` (parsed from ``uri``), opened."""
    return TRANSPORTS[spec.kind](uri, spec)
