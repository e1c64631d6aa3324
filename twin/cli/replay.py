"""``heli2dof replay RUN.rrd``: view, export, re-simulate or re-control a recording.

With no action it opens the recording in the rerun viewer; ``--web`` serves the web
viewer on 127.0.0.1 instead and prints its URL. ``--export``, ``--resim`` and
``--controller`` work offline (add ``--spawn`` to open the viewer afterwards).

Examples::

    heli2dof replay runs/annibocc-paper-20260101-120000.rrd
    heli2dof replay RUN.rrd --export signals.parquet
    heli2dof replay RUN.rrd --resim --summary resim.json
    heli2dof replay RUN.rrd --controller smc
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np

from controllers import CONTROLLER_NAMES
from twin.plant.params import ParameterError, load_params
from twin.recording.recorder import RecordingError
from twin.recording.replay import (
    export_recording,
    load_recording,
    recontrol,
    resimulate,
    write_resim_recording,
)

__all__ = ["add_parser", "run_replay", "viewer_command"]

#: Loopback address the viewers' servers bind to (rerun's own default is 0.0.0.0).
WEB_BIND = "127.0.0.1"
#: How long a just-started native viewer is watched for an immediate failure, s.
VIEWER_STARTUP_S = 2.0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``replay`` command."""
    p = sub.add_parser("replay", help="view, export, re-simulate or re-control a recording",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rrd", type=Path, metavar="RUN.rrd")
    p.add_argument("--web", action="store_true",
                   help=f"serve the web viewer on {WEB_BIND} and print its URL")
    p.add_argument("--web-port", type=int, default=9090, metavar="PORT",
                   help="HTTP port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9877, metavar="PORT",
                   help="gRPC port behind the web viewer (default 9877)")
    p.add_argument("--export", type=Path, default=None, metavar="OUT.csv|OUT.parquet",
                   help="write every signal as a column named <entity path>:<series key>")
    p.add_argument("--resim", action="store_true",
                   help="re-simulate the recorded commands on the twin and report divergence")
    p.add_argument("--params", default=None, metavar="PRESET|FILE.toml",
                   help="plant for --resim (default: the recorded plant)")
    p.add_argument("--resim-out", type=Path, default=None, metavar="PATH.rrd",
                   help="re-simulation recording (default RUN.resim.rrd)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None,
                   help="run this controller over the recorded states; compare commands")
    p.add_argument("--summary", type=Path, default=None, metavar="PATH.json",
                   help="write the --resim / --controller figures as JSON")
    p.add_argument("--spawn", action="store_true",
                   help="open the viewer after --export/--resim/--controller")
    p.set_defaults(func=run_replay)
    return p


def viewer_command(paths: list[Path], *, web: bool = False, web_port: int = 9090,
                   grpc_port: int = 9877) -> list[str]:
    """The ``rerun`` command line that opens ``paths`` (native or web viewer)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    cmd = [exe, "--bind", WEB_BIND]  # rerun's servers bind 0.0.0.0 unless told otherwise
    if web:
        cmd += ["--serve-web", "--web-viewer-port", str(web_port), "--port", str(grpc_port)]
    return cmd + [str(p) for p in paths]


def web_url(web_port: int, grpc_port: int) -> str:
    """URL of the served web viewer, pointing at its gRPC proxy."""
    proxy = urllib.parse.quote(f"rerun+http://{WEB_BIND}:{grpc_port}/proxy", safe="")
    return f"http://{WEB_BIND}:{web_port}/?url={proxy}"


def _fmt(values: Any, scale: float = 1.0, fmt: str = "{:12.3e}") -> str:
    return " ".join(fmt.format(float(v) * scale) for v in values)


def run_replay(args: argparse.Namespace) -> int:
    """Execute ``heli2dof replay``; returns the exit status."""
    try:
        return _run(args)
    except (RecordingError, ParameterError) as exc:
        print(f"heli2dof replay: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    recording = load_recording(args.rrd)
    outcome = recording.outcome or {}
    print(f"recording {args.rrd}: {recording.n} steps, controller "
          f"{recording.meta.get('controller')}, plant "
          f"{(recording.meta.get('plant') or {}).get('name')}, "
          f"stop: {outcome.get('stop_reason', 'unknown')}")
    summary: dict[str, Any] = {"recording": str(args.rrd)}
    to_view = [args.rrd]
    acted = False
    if args.export is not None:
        acted = True
        try:
            out = export_recording(recording, args.export)
        except ValueError as exc:
            raise RecordingError(str(exc)) from None
        print(f"exported {len(recording.signals)} signals x {recording.n} steps to {out}")
    if args.resim:
        acted = True
        params = None if args.params is None else load_params(args.params)
        result = resimulate(recording, params)
        body = result.summary()
        summary.update(body)
        print(f"re-simulation on '{body['params']}' against the recorded {body['compared_to']} "
              f"state, {body['steps']} steps")
        print(f"  {'':<26} {'pitch':>12} {'yaw':>12}")
        print(f"  {'RMS divergence [rad]':<26} {_fmt(body['rms_divergence_rad'])}")
        print(f"  {'max divergence [rad]':<26} {_fmt(body['max_divergence_rad'])}")
        print(f"  {'max divergence [deg]':<26} "
              f"{_fmt(body['max_divergence_rad'], 180 / np.pi, '{:12.4f}')}")
        out = args.resim_out or args.rrd.with_suffix(".resim.rrd")
        write_resim_recording(recording, result, out)
        summary["resim_recording"] = str(out)
        to_view.append(out)
        print(f"re-simulation recording: {out}\n  view both: rerun {args.rrd} {out}")
    if args.controller is not None:
        acted = True
        rc = recontrol(recording, args.controller)
        body = rc.summary()
        summary["recontrol"] = body
        print(f"controller '{rc.controller}' over the recorded states: {rc.steps_run} steps, "
              f"{rc.stop_reason}")
        print(f"  {'':<26} {'pitch':>12} {'yaw':>12}")
        print(f"  {'RMS |u_new - u_rec| [V]':<26} {_fmt(body['rms_command_difference_v'])}")
        print(f"  {'max |u_new - u_rec| [V]':<26} {_fmt(body['max_command_difference_v'])}")
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"summary written to {args.summary}")
    if acted and not (args.spawn or args.web):
        return 0
    cmd = viewer_command(to_view, web=args.web, web_port=args.web_port, grpc_port=args.grpc_port)
    if args.web:
        print(f"serving the web viewer at {web_url(args.web_port, args.grpc_port)}  "
              "(Ctrl-C to stop)", flush=True)
        try:
            return subprocess.run(cmd, check=False).returncode
        except KeyboardInterrupt:
            return 0
    # the viewer outlives us: its stderr goes to a file, not a pipe that would break
    with tempfile.TemporaryFile(mode="w+") as err:
        try:
            proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                                    stderr=err)
        except OSError as exc:
            raise RecordingError(f"cannot start the rerun viewer ({cmd[0]}): {exc}") from None
        try:  # a viewer that cannot open a window (no display) exits at once
            code = proc.wait(timeout=VIEWER_STARTUP_S)
        except subprocess.TimeoutExpired:
            print(f"opened the rerun viewer: {' '.join(cmd)}")
            return 0
        if code == 0:
            return 0
        err.seek(0)
        tail = err.read().strip().splitlines()[-3:]
    print(f"heli2dof replay: error: the rerun viewer exited with status {code}"
          f"{': ' + ' | '.join(tail) if tail else ''}\n  no display? serve it instead: "
          f"heli2dof replay {args.rrd} --web", file=sys.stderr)
    return 1
