"""Loopback helpers for exercising the MAVLink rig path without hardware.

- :func:`serve_in_thread` runs a :class:`~twin.hal.mavlink.server.RigServer` on a loopback port
  (bound to port 0: the kernel picks it) in a background thread;
- :func:`serve_in_process` runs ``heli2dof rig`` in its own process, so that the host's
  garbage collection or GIL cannot stall the rig (use it wherever timing matters);
- :class:`UdpRelay` forwards datagrams between a host and a rig and puts faults between
  them: loss, delay, duplication and reordering each way (seeded), or a cut cable;
- :func:`flood_in_process` floods a rig from N sockets of another process at a total frame
  rate, and measures the rate it achieved.

Tests and ``tools/`` scripts use them.
"""

from __future__ import annotations

import heapq
import json
import os
import re
import select
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.hal.base import RigError
from twin.hal.mavlink.server import RigServer

__all__ = ["serve_in_thread", "serve_in_process", "RigProcess", "UdpRelay", "LinkFaults",
           "HELI2DOF", "Flood", "flood_in_process"]


@contextmanager
def serve_in_thread(params: Any = "paper", **kwargs: Any) -> Iterator[RigServer]:
    """Serve a twin on ``udpin:127.0.0.1:<kernel-chosen port>`` in a daemon thread.

    Parameters
    ----------
    params
        Served plant (preset, TOML path or parameters).
    **kwargs
        Passed to :class:`~twin.hal.mavlink.server.RigServer` (``lockstep``, ``signing_key``, ...;
        ``listen`` replaces the default URI).

    Yields
    ------
    RigServer
        The running server; ``server.address`` is its (host, port). It is stopped and
        closed on exit.
    """
    listen = kwargs.pop("listen", "udpin:127.0.0.1:0")
    server = RigServer(listen, params, **kwargs)
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, args=(stop,), daemon=True,
                              name="heli2dof-rig")
    thread.start()
    server.ready.wait(5.0)
    try:
        yield server
    finally:
        stop.set()
        thread.join(5.0)
        server.close()


@dataclass
class RigProcess:
    """A ``heli2dof rig`` process and the URI a host reaches it at."""

    proc: subprocess.Popen
    uri: str
    port: int
    #: Everything the rig wrote to stderr so far, and the thread that keeps reading it
    #: (a full pipe would block the rig); set by :func:`serve_in_process`.
    stderr_lines: list[str] = field(default_factory=list)
    drain: threading.Thread | None = None

    def finish(self, timeout: float = 20.0) -> tuple[int, str, str]:
        """Stop the rig (SIGTERM unless it already ended) and return (rc, stdout, stderr),
        stderr whole: what the drain thread read and the rest up to the rig's exit."""
        if self.proc.poll() is None:
            self.proc.terminate()
        if self.drain is None:
            try:
                out, err = self.proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, err = self.proc.communicate()
            return self.proc.returncode, out, "".join(self.stderr_lines) + err
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        out = self.proc.stdout.read() if self.proc.stdout is not None else ""
        self.drain.join(timeout=5.0)  # ends at the pipe's EOF, once the rig has exited
        return self.proc.returncode, out, "".join(self.stderr_lines)


#: ``python -c HELI2DOF ARGS...`` runs the ``heli2dof`` command (without runpy's warning
#: about ``-m twin.cli.main``).
HELI2DOF = "import sys; from twin.cli.main import main; sys.exit(main(sys.argv[1:]))"

_SERVING = re.compile(r"serving the .* twin on (\S+):(\d+)")


@contextmanager
def serve_in_process(*args: str, listen: str = "udpin:127.0.0.1:0",
                     start_timeout: float = 60.0) -> Iterator[RigProcess]:
    """Run ``heli2dof rig --listen LISTEN ARGS...`` in its own process.

    The rig binds port 0 and announces its port on stderr; this waits for that line.

    Yields
    ------
    RigProcess
        ``uri`` is the matching host URI (``udpout:``/``tcp:`` to the bound port).
    """
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", HELI2DOF, "rig", "--listen", listen,
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    t_end = time.monotonic() + start_timeout
    lines = []
    port = None
    while time.monotonic() < t_end and port is None:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = _SERVING.search(line)
        if m:
            port = int(m.group(2))
    if port is None:
        proc.kill()
        out, err = proc.communicate()
        raise RigError("the rig process did not start: " + "".join(lines) + err)
    scheme = "tcp" if listen.startswith(("tcp:", "tcpin:")) else "udpout"
    rig = RigProcess(proc, f"{scheme}:127.0.0.1:{port}", port, stderr_lines=lines)
    # keep stderr flowing (a full pipe would block the rig)
    rig.drain = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    rig.drain.start()
    try:
        yield rig
    finally:
        rig.finish()
        rig.stderr_tail = "".join(lines)  # type: ignore[attr-defined]


@dataclass
class LinkFaults:
    """Faults of one direction of a :class:`UdpRelay`.

    Attributes
    ----------
    drop
        Probability that a datagram is lost.
    delay
        Extra delay of every datagram, s.
    duplicate
        Probability that a datagram is sent twice.
    reorder
        Probability that a datagram is held back behind the next one (up to 5 ms).
    """

    drop: float = 0.0
    delay: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0


class UdpRelay:
    """Forward UDP between one client and ``target`` with faults; :meth:`cut` drops all.

    Parameters
    ----------
    target
        (host, port) of the rig.
    to_rig, to_host
        Faults host -> rig and rig -> host.
    seed
        Seed of the fault generator.
    """

    def __init__(self, target: tuple[str, int], *, to_rig: LinkFaults | None = None,
                 to_host: LinkFaults | None = None, seed: int = 0) -> None:
        self.target = target
        self.to_rig = to_rig or LinkFaults()
        self.to_host = to_host or LinkFaults()
        self.rng = np.random.default_rng(seed)
        self.sock_client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_client.bind(("127.0.0.1", 0))
        self.sock_rig = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_rig.bind(("127.0.0.1", 0))
        self.client: tuple[str, int] | None = None
        self.is_cut = threading.Event()
        self.counts = {"forwarded": 0, "dropped": 0, "duplicated": 0, "reordered": 0}
        self._queue: list[tuple[float, int, socket.socket, bytes, Any]] = []
        self._n = 0
        self._held: dict[int, tuple[socket.socket, bytes, Any, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="udp-relay")
        self._thread.start()

    @property
    def port(self) -> int:
        """The port a client connects to (``udpout:127.0.0.1:<port>``)."""
        return int(self.sock_client.getsockname()[1])

    @property
    def uri(self) -> str:
        """The host URI through the relay."""
        return f"udpout:127.0.0.1:{self.port}"

    def cut(self) -> None:
        """Drop all traffic from now on, both ways."""
        self.is_cut.set()

    def close(self) -> None:
        """Stop forwarding and release the sockets."""
        self._stop.set()
        self._thread.join(2.0)
        self.sock_client.close()
        self.sock_rig.close()

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _forward(self, out: socket.socket, data: bytes, dest: Any, f: LinkFaults,
                 now: float) -> None:
        rng = self.rng
        if f.drop and rng.random() < f.drop:
            self.counts["dropped"] += 1
            return
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        key = id(out)
        for _ in range(copies):
            held = self._held.pop(key, None)
            if f.reorder and held is None and rng.random() < f.reorder:
                self.counts["reordered"] += 1
                self._held[key] = (out, data, dest, now + 0.005)
                continue
            self._schedule(now + f.delay, out, data, dest)
            if held is not None:  # the held datagram goes out after this one
                self._schedule(now + f.delay, held[0], held[1], held[2])

    def _schedule(self, when: float, out: socket.socket, data: bytes, dest: Any) -> None:
        self._n += 1
        heapq.heappush(self._queue, (when, self._n, out, data, dest))

    def _flush(self, now: float) -> None:
        for key, held in list(self._held.items()):
            if held[3] <= now:  # nothing came after it: release it anyway
                del self._held[key]
                self._schedule(now, held[0], held[1], held[2])
        q = self._queue
        while q and q[0][0] <= now:
            _, _, out, data, dest = heapq.heappop(q)
            try:
                out.sendto(data, dest)
                self.counts["forwarded"] += 1
            except OSError:
                pass

    def _run(self) -> None:
        socks = [self.sock_client, self.sock_rig]
        while not self._stop.is_set():
            now = time.perf_counter()
            wait = 0.05
            if self._queue:
                wait = max(0.0, min(wait, self._queue[0][0] - now))
            if self._held:
                wait = min(wait, 0.001)
            ready, _, _ = select.select(socks, [], [], wait)
            now = time.perf_counter()
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if self.is_cut.is_set():
                    continue
                if s is self.sock_client:
                    self.client = addr
                    self._forward(self.sock_rig, data, self.target, self.to_rig, now)
                elif self.client is not None:
                    self._forward(self.sock_client, data, self.client, self.to_host, now)
            self._flush(time.perf_counter())


# The flood generator: one process, ``sockets`` sockets taking turns, the datagrams due by
# the clock sent every millisecond (a few percent of a core at 50k frames/s in datagrams of
# several frames). It stops when its stdin closes and then prints what it sent.
_FLOOD = textwrap.dedent("""
    import json, socket, sys, threading, time
    port, rate, n, per = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    frame = bytes.fromhex(sys.argv[5])
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    data, dest = frame * per, ("127.0.0.1", port)
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    print(json.dumps([s.getsockname()[1] for s in socks]), flush=True)
    t0 = time.perf_counter()
    sent = 0
    while not done.is_set():
        due = int((time.perf_counter() - t0) * rate / per)
        while sent < due:
            try:
                socks[sent % n].sendto(data, dest)
            except OSError:
                pass
            sent += 1
        time.sleep(0.001)
    wall = time.perf_counter() - t0
    print(json.dumps({"datagrams": sent, "frames": sent * per, "wall_s": wall,
                      "cpu_s": time.process_time()}), flush=True)
""")


@dataclass
class Flood:
    """What a :func:`flood_in_process` sent: filled in when its block ends."""

    sockets: int
    frames_per_datagram: int
    ports: list[int] = field(default_factory=list)   #: the flooding sockets' local ports
    frames: int = 0
    datagrams: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0                                 #: the generator process's CPU time

    @property
    def frames_per_s(self) -> float:
        """Frames per second achieved, all sockets together."""
        return self.frames / self.wall_s if self.wall_s else 0.0

    @property
    def datagrams_per_s(self) -> float:
        """Datagrams per second achieved, all sockets together."""
        return self.datagrams / self.wall_s if self.wall_s else 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain figures for JSON reports."""
        return {"sockets": self.sockets, "frames_per_datagram": self.frames_per_datagram,
                "frames_per_s": self.frames_per_s, "datagrams_per_s": self.datagrams_per_s,
                "frames": self.frames, "wall_s": self.wall_s,
                "cpu_fraction": self.cpu_s / self.wall_s if self.wall_s else 0.0}


@contextmanager
def flood_in_process(port: int, rate: float, *, sockets: int = 4, frames_per_datagram: int = 1,
                     frame: bytes | None = None) -> Iterator[Flood]:
    """Flood ``127.0.0.1:port`` with ``frame`` (default: an unsigned
    ``HIL_ACTUATOR_CONTROLS`` of the host's default ids, 255/190, at full scale) at
    ``rate`` frames per second in all, from ``sockets`` sockets of another process (so that
    neither the rig's nor the caller's GIL carries it), ``frames_per_datagram`` frames in
    each datagram.

    Yields
    ------
    Flood
        Its ports at once; the frames and datagrams sent, the wall and CPU time once the
        block ends.
    """
    if frame is None:
        from pymavlink.dialects.v20 import common as m

        mav = m.MAVLink(None, srcSystem=255, srcComponent=190)
        frame = mav.hil_actuator_controls_encode(0, [1.0] * 16, 128, 1).pack(mav)
    proc = subprocess.Popen([sys.executable, "-c", _FLOOD, str(port), repr(float(rate)),
                             str(sockets), str(frames_per_datagram), frame.hex()],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    flood = Flood(sockets, frames_per_datagram)
    try:
        flood.ports = json.loads(proc.stdout.readline() or "[]")
        yield flood
    finally:
        try:
            proc.stdin.close()
            out = proc.stdout.readline()
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            out = ""
        if out:
            doc = json.loads(out)
            flood.frames, flood.datagrams = doc["frames"], doc["datagrams"]
            flood.wall_s, flood.cpu_s = doc["wall_s"], doc["cpu_s"]
