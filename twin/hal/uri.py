"""Pick a rig backend from a URI, the way ``pymavlink.mavutil.mavlink_connection`` does.

Backends register themselves here: :func:`register_backend` maps a URI prefix to a
factory and the URI options (``?name=value``) that backend understands, so a new backend
is one module and one call, and :func:`open_rig` never changes. Every rig returned is
wrapped in the shared safety layer (:class:`~twin.hal.safety.SafeRig`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qs

import numpy as np

from twin.hal.base import Rig, RigError
from twin.hal.safety import DEFAULT_WATCHDOG_S, Envelope, SafeRig
from twin.plant.params import HeliParams, resolve_params

__all__ = ["open_rig", "register_backend", "Backend", "BACKENDS", "RigOptions"]


@dataclass(frozen=True)
class RigOptions:
    """What :func:`open_rig` knows beyond the URI; each backend takes what it needs."""

    params: str | HeliParams | None = None
    backlash: bool = True
    initial_state: np.ndarray | None = None
    signing_key_file: str | os.PathLike[str] | None = None
    allow_remote: bool = False
    link_timeout: float | None = None
    max_latency: float | None = None
    lock: str | None = None


@dataclass(frozen=True)
class Backend:
    """One registered backend.

    Attributes
    ----------
    prefix
        URI prefix that selects it (``sim:``, ``udpout:``, ``/dev/`` ...).
    factory
        ``factory(uri_without_query, options, uri_options) -> Rig``.
    options
        URI option name -> (parser, help).
    usage
        How a URI of this backend is spelled (for error messages).
    """

    prefix: str
    factory: Callable[[str, RigOptions, dict[str, Any]], Rig]
    options: dict[str, tuple[Callable[[str], Any], str]] = field(default_factory=dict)
    usage: str = ""


#: prefix -> backend, in registration order (longest prefix wins at lookup).
BACKENDS: dict[str, Backend] = {}


def register_backend(prefix: str, factory: Callable[[str, RigOptions, dict[str, Any]], Rig],
                     *, options: dict[str, tuple[Callable[[str], Any], str]] | None = None,
                     usage: str = "") -> None:
    """Make URIs starting with ``prefix`` open ``factory``'s rig."""
    BACKENDS[prefix] = Backend(prefix, factory, dict(options or {}), usage or prefix)


def _plant(opts: RigOptions, default: str = "paper") -> HeliParams:
    return resolve_params(opts.params if opts.params is not None else default)


def _sim_factory(uri: str, opts: RigOptions, uri_options: dict[str, Any]) -> Rig:
    from twin.hal.sim import SimRig

    spec = uri[len("sim:"):] or (opts.params if opts.params is not None else "paper")
    return SimRig(resolve_params(spec), backlash=opts.backlash,
                  initial_state=opts.initial_state, lock=opts.lock)


def _mavlink_factory(uri: str, opts: RigOptions, uri_options: dict[str, Any]) -> Rig:
    from twin.hal.mavlink.host import MavlinkRig  # pymavlink stays inside the backend
    from twin.hal.mavlink.signing import SigningState
    from twin.hal.mavlink.transports import parse_uri

    parse_uri(uri)  # a malformed URI fails here, before anything is opened
    key_file = uri_options.get("signing_key_file", opts.signing_key_file)
    signing = None if key_file is None else SigningState.beside(key_file, link_id=2)
    kwargs: dict[str, Any] = {}
    link_timeout = uri_options.get("link_timeout", opts.link_timeout)
    if link_timeout is not None:
        kwargs["link_timeout"] = link_timeout
    if "slim" in uri_options:   # lockstep: ask for the one-frame sample (default yes)
        kwargs["slim"] = uri_options["slim"]
    return MavlinkRig(uri, _plant(opts), signing=signing,
                      allow_remote=opts.allow_remote or uri_options.get("allow_remote", False),
                      max_latency=uri_options.get("max_latency", opts.max_latency), **kwargs)


def _quanser_factory(uri: str, opts: RigOptions, uri_options: dict[str, Any]) -> Rig:
    # the HIL API (quanser.hardware) is imported only when the rig is opened
    from twin.hal.quanser import QuanserRig
    from twin.hal.quanser_maps import parse_quanser_uri

    qmap, identifier, watchdog_s = parse_quanser_uri(uri, uri_options)
    return QuanserRig(uri, qmap, resolve_params(qmap.preset), identifier=identifier,
                      watchdog_s=watchdog_s)


def _positive_seconds(text: str) -> float:
    v = float(text)
    if not math.isfinite(v) or v <= 0:
        raise ValueError("must be a positive number of seconds")
    return v


def _flag(text: str) -> bool:
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise ValueError("must be true or false")


def _quanser_options() -> dict[str, tuple[Callable[[str], Any], str]]:
    from twin.hal.quanser_maps import URI_OPTIONS

    return dict(URI_OPTIONS)


_MAVLINK_OPTIONS = {
    "signing_key_file": (str, "file holding the MAVLink 2 signing key"),
    "link_timeout": (_positive_seconds, "lockstep: resend for this long, s"),
    "max_latency": (_positive_seconds, "real time: stop past this round trip, s"),
    "allow_remote": (_flag, "permit a non-loopback listening address"),
    "slim": (_flag, "lockstep: ask for the one-frame sample H2D_S64 (default 1)"),
}

register_backend("sim:", _sim_factory, usage="sim:[PRESET|FILE.toml]")
register_backend("quanser:", _quanser_factory, options=_quanser_options(),
                 usage="quanser:aero@0|aero2@0|heli@q8_usb:0|BOARD_TYPE:ID")
for _prefix, _usage in (("udpout:", "udpout:HOST:PORT"), ("udpin:", "udpin:HOST:PORT"),
                        ("udp:", "udp:HOST:PORT"), ("tcp:", "tcp:HOST:PORT"),
                        ("serial:", "serial:/dev/DEVICE[:BAUD]"),
                        ("/dev/", "/dev/DEVICE[:BAUD]"), ("COM", "COMn[:BAUD]")):
    register_backend(_prefix, _mavlink_factory, options=_MAVLINK_OPTIONS, usage=_usage)


def open_rig(
    uri: str,
    *,
    params: str | HeliParams | None = None,
    backlash: bool = True,
    initial_state: np.ndarray | None = None,
    signing_key_file: str | os.PathLike[str] | None = None,
    envelope: Envelope | None = None,
    watchdog_s: float | None = DEFAULT_WATCHDOG_S,
    allow_remote: bool = False,
    link_timeout: float | None = None,
    max_latency: float | None = None,
    lock: str | None = None,
) -> Rig:
    """Construct (not yet open) the rig named by ``uri``, wrapped in the safety layer.

    Parameters
    ----------
    uri
        ``sim:`` (twin with ``params``), ``sim:PRESET_OR_TOML``, or a MAVLink address:
        ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``, a serial device
        (``/dev/ttyUSB0[:BAUD]``). Options may follow as ``?name=value&...`` (MAVLink:
        ``signing_key_file``, ``link_timeout``, ``max_latency``, ``allow_remote``).
    params
        Plant parameters for ``sim:``; for a MAVLink rig, the parameters of the
        physical rig (compared with what the rig states at open).
    backlash
        Gear slack on the twin (``sim:`` only).
    initial_state
        Start state of the twin (``sim:`` only), rad and rad/s.
    signing_key_file
        File holding the MAVLink 2 signing key (MAVLink rigs only; never a literal key).
        The signing timestamps persist beside it.
    envelope
        Safety envelope (default: the pitch stops of the parameters, 2 deg margin).
    watchdog_s
        Host watchdog on the rig clock, s (None: off).
    allow_remote
        Permit a listening URI (``udpin:``) on a non-loopback address.
    link_timeout
        Lockstep: how long the host resends a command without an answer, s (default 2).
    max_latency
        Real time: stop once a round trip exceeds this, s.
    lock
        Axis clamped on the twin (``sim:`` only; a lab rig is clamped by hand).

    Returns
    -------
    SafeRig
        The backend behind the safety layer.

    Raises
    ------
    RigError
        Unknown scheme or option, or a malformed URI; the message names the URI.
    """
    base, _, query = uri.partition("?")
    backend = max((b for p, b in BACKENDS.items() if base.startswith(p)),
                  key=lambda b: len(b.prefix), default=None)
    if backend is None:
        raise RigError(f"unsupported rig URI {uri!r}: expected "
                       + ", ".join(b.usage for b in BACKENDS.values()))
    uri_options: dict[str, Any] = {}
    for name, values in parse_qs(query, keep_blank_values=True).items():
        if name not in backend.options:
            known = ", ".join(backend.options) or "none"
            raise RigError(f"unknown rig URI option {name!r} in {uri!r} (known: {known})")
        if len(values) > 1:
            raise RigError(f"rig URI option {name!r} given {len(values)} times in {uri!r}")
        parse = backend.options[name][0]
        try:
            uri_options[name] = parse(values[-1])
        except ValueError as exc:
            raise RigError(f"rig URI option {name}={values[-1]!r} in {uri!r}: {exc}") from None
    opts = RigOptions(params=params, backlash=backlash, initial_state=initial_state,
                      signing_key_file=signing_key_file, allow_remote=allow_remote,
                      link_timeout=link_timeout, max_latency=max_latency, lock=lock)
    return SafeRig(backend.factory(base, opts, uri_options), envelope=envelope,
                   watchdog_s=watchdog_s)
