"""One MAVLink 2 connection (:class:`MavConnection`), shared by the host backend and the
served twin: a transport (:mod:`twin.hal.mavlink.transports`) with its own codec, frame
budgets and signing state.

pymavlink is used only for its per-connection :class:`MAVLink` codec (common dialect,
MAVLink 2): packing, and decoding of frames this module has already cut out and checked,
except for the four per-step messages, which :mod:`twin.hal.mavlink.codec` frames and
decodes (the same bytes, several times faster; it shares the codec's sequence number and
signing state). Its ``mavutil`` connection classes and import-time dialect globals are not
used.

Receiving, in order, for every frame (:meth:`MavConnection.poll`):

1. the source's frame budget (a token bucket per source address; every resynchronisation
   on bytes that are not a frame spends a token too, and the rest of a datagram or stream
   read is dropped once the budget is empty), so that one flooding
   socket costs little and cannot starve the others: :data:`RATE_LIMIT_FPS` for the
   *priority* peer (the rig's session owner, the host's pinned rig), :data:`SOURCE_LIMIT_FPS`
   for any other; and, while a priority peer is set, one budget shared by all the others
   together (:data:`OTHERS_LIMIT_FPS`), so that the priority peer keeps the link however
   many sockets a flood uses;
2. with a signing key, the signature: a frame that is unsigned, wrongly signed, or not
   newer than its stream's last accepted timestamp is dropped *here*, before it is parsed,
   whatever its message id, and before anyone learns its source
   (:class:`~twin.hal.mavlink.signing.SigningState`);
3. then it is decoded (CRC, payload): a per-step message by :mod:`twin.hal.mavlink.codec`,
   any other by pymavlink. Unknown message ids are counted in one bucket.

Every table keyed by something a peer controls (sources, signing streams, message names)
has a fixed cap with least-recently-used eviction.
"""

from __future__ import annotations

import logging
import os
import re
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from twin.hal.base import LinkLost, RigError
from twin.hal.mavlink import profile
from twin.hal.mavlink.bounded import BoundedTable
from twin.hal.mavlink.codec import (
    CHECKSUM_LEN,
    CRC_EXTRA,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    Framer,
    decode,
)
from twin.hal.mavlink.signing import SigningState
from twin.hal.mavlink.transports import MAX_SOURCES, Address, is_loopback, open_transport, parse_uri

__all__ = ["LinkStats", "MavConnection", "mavlink2", "RATE_LIMIT_FPS", "SOURCE_LIMIT_FPS",
           "OTHERS_LIMIT_FPS", "MAX_TYPES"]

log = logging.getLogger(__name__)

#: Frames per second a single source may send before its frames are dropped unread.
#: Lockstep at its fastest sends about 10k frames/s; the bucket holds a 0.1 s burst.
RATE_LIMIT_FPS = 30_000.0
#: Frames per second any other source than the priority peer may send (0.1 s burst): a
#: ground station sends a few a second, a host before its arm tens.
SOURCE_LIMIT_FPS = 1_000.0
#: Frames per second all sources but the priority peer may send together while one is set
#: (0.1 s burst), however many sockets they use.
OTHERS_LIMIT_FPS = 2_000.0
#: Message names counted at most (LRU beyond).
MAX_TYPES = 64
#: A spinning poll that stopped paying is tried again every this many calls; the
#: contention is judged as often (:meth:`MavConnection._check_contention`).
SPIN_PROBE_EVERY = 16
#: Contended: no spinning for the next SPIN_CONTENDED_CALLS calls (then judged again).
SPIN_CONTENDED_CALLS = 1024
#: The machine's runnable tasks are counted (:func:`runnable_tasks`, about 10-30 us a read
#: here) at the first spinning call, every this many calls and as a pause ends: more than
#: this process may use cores (:func:`usable_cores`) in two counts in a row (the second
#: SPIN_PROBE_EVERY calls later: the host's and the rig's own helper threads are runnable
#: now and then for microseconds) means the CPU is contended. A spinner then holds a core
#: that a runnable task waits for: on a lab PC busy with other work the lockstep does not
#: spin.
SPIN_LOAD_EVERY = 64
#: Where the OS does not count its runnable tasks: contended once the thread was preempted
#: this many times within SPIN_PROBE_EVERY calls (where the count exists this is not used:
#: it pauses the spin when the host and the rig preempt each other on one core with the
#: other core free, and their wake-ups then cross cores: docs/mavlink.md, Lockstep speed).
SPIN_PREEMPTIONS = 2
try:
    import resource
except ImportError:  # not a Unix: no preemption count, spinning judged by its hits only
    _rusage = None
else:
    _rusage = resource.getrusage
    _RUSAGE_WHO = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)
#: a MAVLink 2 frame's bytes besides its payload (header, checksum and, if signed, the
#: signature), by its incompatibility-flags byte; None: an unknown flag (not a frame)
_V2_OVERHEAD: tuple[int | None, ...] = tuple(
    None if f & ~IFLAG_SIGNED else
    HEADER_LEN_V2 + CHECKSUM_LEN + (SIGNATURE_LEN if f & IFLAG_SIGNED else 0)
    for f in range(256))
_V1_OVERHEAD = HEADER_LEN_V1 + CHECKSUM_LEN
_HAS_POLL = hasattr(select, "poll")
#: either start byte (MAVLink 2, MAVLink 1): where a resynchronising parser goes on
_START = re.compile(b"[\xfd\xfe]")
_LOADAVG = "/proc/loadavg"


def runnable_tasks(fd: int | None = None) -> int | None:
    """The machine's runnable tasks now, the reader included (Linux: the numerator of
    ``/proc/loadavg``'s fourth field, the kernel's instantaneous count); None where the
    OS does not tell. ``fd``: ``/proc/loadavg`` kept open (:func:`open_loadavg`), read
    again from its start in one system call (2.5 us here, against 15 us to open, read and
    close it)."""
    try:
        if fd is None:
            with open(_LOADAVG, "rb") as f:
                text = f.read()
        else:
            text = os.pread(fd, 128, 0)
        return int(text.split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        return None


def open_loadavg() -> int | None:
    """``/proc/loadavg`` opened for :func:`runnable_tasks` (None where there is none)."""
    try:
        return os.open(_LOADAVG, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except (OSError, AttributeError):
        return None


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
_SPIN_SCORE_MAX = 8   # spin while score >= 0: +1 a hit, -_SPIN_MISS_COST a miss (>80 % hits)
_SPIN_MISS_COST = 4


@dataclass
class LinkStats:
    """Counters of one connection (all since open). Every dict here is bounded."""

    tx_packets: int = 0
    bad_data: int = 0            #: bytes/frames that failed to parse (CRC, length, prefix)
    rejected_signature: int = 0  #: unsigned, wrongly signed or replayed frames
    #: frames dropped unread by a source's frame budget (a datagram of the priority peer's
    #: others, dropped whole while their shared budget is empty, counts once)
    rate_limited: int = 0
    unknown_id: int = 0          #: frames with a message id outside the dialect
    #: frames decoded, by message name (the first :data:`MAX_TYPES` names)
    by_type: dict[str, int] = field(default_factory=dict)
    other_types: int = 0         #: frames decoded of further names

    @property
    def rx_packets(self) -> int:
        """Frames decoded (every name): counted once each, under its name."""
        return sum(self.by_type.values()) + self.other_types

    def as_dict(self) -> dict[str, Any]:
        """Plain counters for JSON reports."""
        return {"rx_packets": self.rx_packets, "tx_packets": self.tx_packets,
                "bad_data": self.bad_data, "rejected_signature": self.rejected_signature,
                "rate_limited": self.rate_limited, "unknown_id": self.unknown_id}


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
    spin_policy
        How :meth:`poll` waits when asked to spin (one of
        :data:`~twin.hal.mavlink.profile.SPIN_POLICIES`; default
        :data:`~twin.hal.mavlink.profile.LOCKSTEP_SPIN_POLICY`, read when the connection
        opens).

    Raises
    ------
    RigError
        A non-loopback listening address without ``allow_remote``.
    LinkLost
        The transport cannot be opened, or a listening address's name does not resolve.
    """

    def __init__(self, uri: str, *, system_id: int, component_id: int,
                 signing: SigningState | None = None, allow_remote: bool = False,
                 spin_policy: str | None = None) -> None:
        policy = profile.LOCKSTEP_SPIN_POLICY if spin_policy is None else spin_policy
        if policy not in profile.SPIN_POLICIES:
            raise RigError(f"unknown lockstep spin policy {policy!r}: expected one of "
                           f"{', '.join(profile.SPIN_POLICIES)}")
        self.spin_policy = policy
        self._spins = policy != "never"
        self._judge_contention = policy == "adaptive"
        self._cores = usable_cores()
        #: /proc/loadavg kept open for the contention counts (adaptive policy only)
        self._loadavg_fd = open_loadavg() if self._judge_contention else None
        self._counts_runnable = runnable_tasks(self._loadavg_fd) is not None
        self._load_suspect = False   # the last count was over the cores: count again
        self.uri = uri
        self.spec = parse_uri(uri)
        if self.spec.listens and not allow_remote and not is_loopback(self.spec.host):
            try:   # a name that resolves to nothing is a typo, not a remote address
                socket.getaddrinfo(self.spec.host, None)
            except OSError as exc:
                raise LinkLost(f"{uri}: cannot resolve {self.spec.host!r}: {exc}") from None
            raise RigError(f"{uri}: refusing to bind the non-loopback address "
                           f"{self.spec.host!r} without --allow-remote")
        self.transport = open_transport(uri, self.spec)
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
        #: the wait: one ``select.poll`` object kept while the transport's sockets stay
        #: the same (registered file descriptors; re-registered when they change)
        self._poller: Any = None
        self._polled: list[int] = []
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
        """The transport's file descriptor (for ``select`` or ``poll``)."""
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
        """The hand-written framer of the per-step messages (:mod:`twin.hal.mavlink.codec`),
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

    def poll(self, timeout: float = 0.0, spin: float = 0.0, first: bool = False
             ) -> list[tuple[Any, Address]]:
        """Messages received within ``timeout`` s (returns early once data arrived).

        With ``spin`` > 0 the transport is first read without blocking for up to that long
        (s) before ``poll`` waits for the rest: an answer expected within microseconds
        (lockstep) then costs no sleep and wake-up of the process. How, is the connection's
        ``spin_policy`` (:data:`~twin.hal.mavlink.profile.LOCKSTEP_SPIN_POLICY`): ``never``
        does not spin; ``always`` and ``adaptive`` stop while it does not pay (the data
        keeps arriving after the window, as on a loaded machine where the peer waits for a
        core) and probe again every :data:`SPIN_PROBE_EVERY` calls, and ``adaptive`` also
        stops for :data:`SPIN_CONTENDED_CALLS` calls while the CPU is contended (the
        machine has more runnable tasks than this process has cores:
        :meth:`_check_contention`).

        Frames over a source's budget, failing the signing checks, or unparseable are
        counted and dropped; messages carry ``signing_link_id`` (the frame's signing link)
        when signed. ``first`` (lockstep, while a run steps): once the priority peer's socket
        gave a datagram, read no further this call (the transport's ``recv(first=True)``):
        that datagram answers the step, the rest waits microseconds for the next call.
        """
        recv = self.transport.recv

        received = None
        if spin > 0.0 and timeout > 0.0 and self._spins:
            calls = self._spin_calls = self._spin_calls + 1
            if calls % SPIN_PROBE_EVERY == 1 and self._judge_contention:
                self._check_contention(calls)   # from the first call: 1, 17, 33, ...
            if calls >= self._spin_off_until and (
                    self._spin_score >= 0 or calls % SPIN_PROBE_EVERY == 0):
                clock = time.perf_counter
                t0 = clock()
                t_end = t0 + min(spin, timeout)
                while not received and clock() < t_end:
                    received = recv(first)
                if received:
                    self._spin_score = min(self._spin_score + 1, _SPIN_SCORE_MAX)
                else:
                    self._spin_score = max(self._spin_score - _SPIN_MISS_COST,
                                           -_SPIN_SCORE_MAX)
                timeout -= clock() - t0
        if not received:
            wait = getattr(self.transport, "recv_wait", None)
            if wait is not None and timeout > 0.0:   # one system call: wait and read
                received = wait(timeout, first)
                if not received:
                    return []
            else:
                if timeout > 0.0 and not self._wait(timeout):
                    return []
                received = recv(first)
        out: list[tuple[Any, Address]] = []
        datagram = self.transport.datagram
        prio = self._priority
        for data, addr in received:
            if datagram:
                if prio is not None and addr != prio and not self._others_left():
                    self.stats.rate_limited += 1   # the whole datagram, unread and uncopied
                    continue
                self._frames(data if type(data) is bytearray else bytearray(data), addr, out)
            else:
                buf = self._streams.setdefault(addr, bytearray())
                buf += data
                rest = self._frames(buf, addr, out)
                self._streams[addr] = buf[rest:]
                if len(self._streams) > MAX_SOURCES:
                    self._streams.pop(next(iter(self._streams)))
        if self.signing is not None:
            self.save_signing()
        return out

    def _wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the transport's sockets to be readable: False if
        none became so (or one was closed). One ``select.poll`` object, registered once for
        the sockets (a fraction of ``select.select``'s cost a call here, which builds its
        descriptor sets each time); ``poll`` counts milliseconds, rounded up."""
        fds = getattr(self.transport, "filenos", None)
        socks = fds() if fds else [self.transport]
        if not _HAS_POLL:   # not a Unix
            try:
                return bool(select.select(socks, [], [], timeout)[0])
            except (OSError, ValueError):
                return False
        keys = [s.fileno() for s in socks]
        if keys != self._polled:
            if -1 in keys:   # a socket was closed under us: nothing to wait on
                return False
            poller = select.poll()
            for fd in keys:
                poller.register(fd, select.POLLIN)
            self._poller, self._polled = poller, keys
        try:
            ready = self._poller.poll(timeout * 1e3)
        except (OSError, ValueError):
            return False
        for _, ev in ready:
            if ev & select.POLLNVAL:   # a closed descriptor
                self._polled = []
                return False
        return bool(ready)

    @property
    def spinning(self) -> bool:
        """Whether a poll asked to spin may spin now: False under the ``never`` policy, and
        under ``adaptive`` for :data:`SPIN_CONTENDED_CALLS` calls once the CPU was judged
        contended (:meth:`_check_contention`); the spin's hits judge it further."""
        return self._spins and self._spin_calls >= self._spin_off_until

    def _check_contention(self, calls: int) -> None:
        """Stop spinning for :data:`SPIN_CONTENDED_CALLS` calls once the CPU is contended:
        the machine has more runnable tasks than this process has cores (counted at the
        first call, every :data:`SPIN_LOAD_EVERY` calls and as a pause ends; a pause starts
        once two counts :data:`SPIN_PROBE_EVERY` calls apart are over, and goes on if the
        count is still over as it ends); where the OS does not count them, once this thread
        was preempted (involuntary context switches, :func:`resource.getrusage`) at least
        :data:`SPIN_PREEMPTIONS` times within the last :data:`SPIN_PROBE_EVERY` calls. A
        spinning process then holds a core that another task waits for, and loses the
        scheduler's preference for a waking sleeper."""
        if self._counts_runnable:
            ending = calls == self._spin_off_until
            if self._load_suspect or ending or calls % SPIN_LOAD_EVERY == 1:
                runnable = runnable_tasks(self._loadavg_fd)
                over = runnable is not None and runnable > self._cores
                # a pause starts on two counts in a row (a thread of either side, runnable
                # for microseconds, is not a load) and goes on as it ends on one
                if over and (self._load_suspect or ending):
                    self._spin_off_until = calls + SPIN_CONTENDED_CALLS
                    over = False
                self._load_suspect = over
        elif _rusage is not None:
            n = _rusage(_RUSAGE_WHO).ru_nivcsw
            if calls > 1 and n - self._nivcsw >= SPIN_PREEMPTIONS:  # (1: the first count)
                self._spin_off_until = calls + SPIN_CONTENDED_CALLS
            self._nivcsw = n

    def _frames(self, buf: bytearray, addr: Address, out: list[tuple[Any, Address]]) -> int:
        """Cut ``buf`` into frames, check and decode them into ``out``; returns the index
        of the first byte not consumed (an incomplete frame at the end of a stream)."""
        i, n = 0, len(buf)
        stats = self.stats
        by = stats.by_type
        signing = self.signing
        budget = None   # the source's budgets, looked up at its first whole frame
        while i < n:
            magic = buf[i]
            if magic == MAGIC_V2:   # (the common case first)
                if n - i < HEADER_LEN_V2:
                    break
                extra = _V2_OVERHEAD[buf[i + 2]]
                if extra is None:  # unknown incompatibility flag: not a frame
                    i = self._skip(buf, i + 1, addr)
                    continue
                length = buf[i + 1] + extra
            elif magic == MAGIC_V1:
                if n - i < HEADER_LEN_V1:
                    break
                length = buf[i + 1] + _V1_OVERHEAD
            else:   # not a start byte
                i = self._skip(buf, i, addr)
                continue
            if n - i < length:
                break
            if budget is None:   # refilled once: the clock is the datagram's
                budget, shared = self._source_budget(addr)
            # before the copy: a flood's frames cost little (as _admit, per frame)
            if budget.tokens < 1.0:
                stats.rate_limited += 1
                i += length
                continue
            budget.tokens -= 1.0
            if shared is not None:
                if shared.tokens < 1.0:
                    stats.rate_limited += 1
                    i += length
                    continue
                shared.tokens -= 1.0
            frame = buf if length == n else buf[i:i + length]   # a whole datagram: no copy
            if signing is not None and (magic != MAGIC_V2 or not signing.verify(frame)):
                stats.rejected_signature += 1
                i += length
                continue
            msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16) if magic == MAGIC_V2 else -1
            if msgid in CRC_EXTRA:  # a per-step message: the hand-written decoder
                msg = decode(frame, msgid)
                if msg is None:
                    stats.bad_data += 1
                    i += 1
                    continue
                i += length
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
                msg.signing_link_id = frame[-SIGNATURE_LEN]
            name = msg.msgname   # get_type() of both codecs' messages (unknown ids are out)
            if name in by:   # (each frame counted once: rx_packets is their sum)
                by[name] += 1
            elif len(by) < MAX_TYPES:
                by[name] = 1
            else:
                stats.other_types += 1
            out.append((msg, addr))
        return i

    def _skip(self, buf: bytearray, i: int, addr: Address) -> int:
        """Count bytes of ``buf`` that are no frame and go on at the next start byte from
        ``i`` (one scan for both kinds); the resynchronisation spends a frame of
        ``addr``'s budget (:meth:`_admit`), and once that is empty the rest of ``buf`` is
        dropped unread (returns its length): garbage costs a flooding source as much as
        frames do."""
        self.stats.bad_data += 1
        if not self._admit(addr):
            self.stats.rate_limited += 1
            return len(buf)
        m = _START.search(buf, i)
        return len(buf) if m is None else m.start()

    def _admit(self, addr: Address) -> bool:
        """Spend one frame of ``addr``'s budget (and, unless ``addr`` is the priority peer
        while one is set, of the others' shared budget); False if one is exhausted."""
        b, shared = self._source_budget(addr)
        if b.tokens < 1.0:
            return False
        b.tokens -= 1.0
        if shared is None:
            return True
        if shared.tokens < 1.0:
            return False
        shared.tokens -= 1.0
        return True

    def _source_budget(self, addr: Address) -> tuple[_Budget, _Budget | None]:
        """``addr``'s budget (made at its first frame, marked as used) and the others'
        shared budget it also spends (None: it is the priority peer, or none is set), both
        refilled to the clock now: what :meth:`_admit` spends a frame of, looked up once a
        datagram (its frames then spend a token each, as :meth:`_Budget.spend` at the
        same clock would)."""
        now = time.monotonic()
        prio = self._priority
        mine = prio is not None and addr == prio
        rate = RATE_LIMIT_FPS if mine else SOURCE_LIMIT_FPS
        budgets = self._budgets
        b = budgets.get(addr)
        if b is None:
            b = budgets[addr] = _Budget(now, rate)
        else:
            budgets.move_to_end(addr)
            # b.has(now, rate) inlined (every datagram of every peer)
            b.rate = rate
            tokens, cap = b.tokens + (now - b.t) * rate, rate * 0.1
            b.tokens = tokens if tokens < cap else cap
            b.t = now
        if prio is None or mine:
            return b, None
        shared = self._others
        shared.has(now, OTHERS_LIMIT_FPS)
        return b, shared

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
            fd, self._loadavg_fd = self._loadavg_fd, None
            if fd is not None:
                os.close(fd)
            self.transport.close()
