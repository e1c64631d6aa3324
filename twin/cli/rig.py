"""``heli2dof rig``: serve the twin as a MAVLink rig.

Examples
--------
Terminal 1 (the "rig")::

    heli2dof rig --listen udpin:127.0.0.1:14560 --lockstep

Terminal 2 (the controller PC)::

    heli2dof simulate --rig udpout:127.0.0.1:14560

Without ``--lockstep`` the twin runs in real time at the preset's control rate and reports
its period jitter and overruns on exit (Ctrl-C, or after ``--duration``). With
``--signing-key-file`` all traffic is MAVLink 2 signed; the host then needs the same file
(``simulate --signing-key-file``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from pathlib import Path

from twin.plant.params import PRESET_NAMES

__all__ = ["add_parser", "run_rig"]

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``rig`` command."""
    p = sub.add_parser("rig", help="serve the twin as a MAVLink rig",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", default="udpin:127.0.0.1:14560", metavar="URI",
                   help="udpin:HOST:PORT (default udpin:127.0.0.1:14560), udpout:... or tcp:...")
    p.add_argument("--params", default="paper", metavar="PRESET|FILE.toml",
                   help=f"served plant: {', '.join(PRESET_NAMES)} or a TOML file")
    p.add_argument("--lockstep", action="store_true",
                   help="step one control period per actuator message (default: real time)")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits, 32 bytes or a passphrase)")
    p.add_argument("--no-backlash", action="store_true", help="twin without gear slack")
    p.add_argument("--watchdog-ms", type=float, default=50.0, metavar="MS",
                   help="zero and latch the motors this long after the last command (50)")
    p.add_argument("--no-exact", action="store_true",
                   help="omit the float64 state supplement (behave like lab firmware)")
    p.add_argument("--allow-remote", action="store_true",
                   help="permit a non-loopback --listen address")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds of wall time (default: until Ctrl-C)")
    p.add_argument("--stats", type=Path, default=None, metavar="PATH.json",
                   help="write counters and free-running jitter figures here on exit")
    p.set_defaults(func=run_rig)
    return p


def run_rig(args: argparse.Namespace) -> int:
    """Execute ``heli2dof rig``; returns the exit status."""
    from twin.hal.base import RigError
    from twin.hal.mavlink_link import load_signing_key
    from twin.hal.server import RigServer

    try:
        key = None if args.signing_key_file is None else load_signing_key(args.signing_key_file)
        server = RigServer(args.listen, args.params, lockstep=args.lockstep, signing_key=key,
                           backlash=not args.no_backlash, watchdog_s=args.watchdog_ms * 1e-3,
                           allow_remote=args.allow_remote, exact=not args.no_exact)
    except (RigError, OSError) as exc:
        log.error("cannot serve: %s", exc)
        return 2
    sys.stderr.write(f"heli2dof rig: serving the {server.params.name} twin on {args.listen} "
                     f"({'lockstep' if args.lockstep else 'free-running'}"
                     f"{', signed' if key else ''}); Ctrl-C to stop\n")
    sys.stderr.flush()
    stop = threading.Event()
    try:
        stats = server.serve(stop, duration=args.duration)
    except KeyboardInterrupt:
        stats = server.stats
    finally:
        server.close()
    report = {"steps": stats.steps, "ignored": stats.ignored, "clamped": stats.clamped,
              "watchdog_trips": len(stats.watchdog_trips),
              "rx_packets": server.conn.stats.rx_packets,
              "bad_data": server.conn.stats.bad_data,
              "rejected_signature": server.conn.stats.rejected_signature}
    if not args.lockstep:
        report["timing"] = stats.timing()
    text = json.dumps(report, indent=2)
    log.info("rig stats: %s", text)
    if args.stats is not None:
        args.stats.parent.mkdir(parents=True, exist_ok=True)
        args.stats.write_text(text + "\n")
    sys.stdout.write(text + "\n")
    return 0
