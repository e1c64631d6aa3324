"""Loopback helpers for exercising the MAVLink rig path without hardware.

:func:`serve_in_thread` runs a :class:`~twin.hal.server.RigServer` on a free loopback port
in a background thread; :class:`UdpRelay` forwards datagrams between a host and a rig and
can be cut, to simulate a pulled cable. Tests and ``tools/`` scripts use them.
"""

from __future__ import annotations

import select
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from twin.hal.server import RigServer

__all__ = ["serve_in_thread", "UdpRelay", "free_udp_port"]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def serve_in_thread(params: Any = "paper", **kwargs: Any) -> Iterator[RigServer]:
    """Serve a twin on ``udpin:127.0.0.1:<free port>`` in a daemon thread.

    Parameters
    ----------
    params
        Served plant (preset, TOML path or parameters).
    **kwargs
        Passed to :class:`~twin.hal.server.RigServer` (``lockstep``, ``signing_key``, ...).

    Yields
    ------
    RigServer
        The running server; ``server.address`` is its (host, port). It is stopped and
        closed on exit.
    """
    server = RigServer("udpin:127.0.0.1:0", params, **kwargs)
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


class UdpRelay:
    """Forward UDP between one client and ``target``; :meth:`cut` drops everything.

    Parameters
    ----------
    target
        (host, port) of the rig.
    """

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.sock_client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_client.bind(("127.0.0.1", 0))
        self.sock_rig = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_rig.bind(("127.0.0.1", 0))
        self.client: tuple[str, int] | None = None
        self.is_cut = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="udp-relay")
        self._thread.start()

    @property
    def port(self) -> int:
        """The port a client connects to (``udpout:127.0.0.1:<port>``)."""
        return int(self.sock_client.getsockname()[1])

    def cut(self) -> None:
        """Drop all traffic from now on, both ways."""
        self.is_cut.set()

    def close(self) -> None:
        """Stop forwarding and release the sockets."""
        self._stop.set()
        self._thread.join(2.0)
        self.sock_client.close()
        self.sock_rig.close()

    def _run(self) -> None:
        socks = [self.sock_client, self.sock_rig]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if self.is_cut.is_set():
                    continue
                try:
                    if s is self.sock_client:
                        self.client = addr
                        self.sock_rig.sendto(data, self.target)
                    elif self.client is not None:
                        self.sock_client.sendto(data, self.client)
                except OSError:
                    pass
