"""heli2dof replay RUN.rrd: view, export, re-simulate, re-control or repair a recording.

With no action it opens the recording in the rerun viewer; --web serves the web viewer
on 127.0.0.1 instead and prints its URL once it answers. --export, --resim and
--controller work offline (add --spawn to open the viewer afterwards). A recording whose
writer was killed (no RRD footer) is read with a warning, every complete chunk
recovered; --repair writes a finished copy of it.

Examples:

    heli2dof replay runs/annibocc-paper-20260101-120000.rrd
    heli2dof replay RUN.rrd --export signals.parquet
    heli2dof replay RUN.rrd --resim --summary resim.json
    heli2dof replay RUN.rrd --controller smc
    heli2dof replay RUN.rrd --repair            # writes RUN.repaired.rrd
    heli2dof replay annibocc.rrd smc.rrd --compare      # the runs overlaid, results side by side
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from twin.cli.parsing import (
    CONTROLLER_METAVAR,
    CommandError,
    check_writable,
    controller_spec,
    plain,
    write_output,
)
from twin.display import NO_DISPLAY, has_display
from twin.plant.params import ParameterError, load_params
from twin.recording.recorder import RecordingError
from twin.recording.replay import (
    export_recording,
    load_recording,
    recontrol,
    repair_recording,
    rerun_executable,
    resimulate,
    stream_recording,
    write_resim_recording,
)
from twin.text import counted

__all__ = ["add_parser", "run_replay", "viewer_command"]

#: Loopback address the viewers' servers bind to (rerun's own default is 0.0.0.0).
WEB_BIND = "127.0.0.1"
#: How long a just-started native viewer is watched for an immediate failure, s.
VIEWER_STARTUP_S = 2.0
#: How long the web viewer's server may take to answer before replay gives up, s.
WEB_STARTUP_S = 30.0
#: How long a stopped web viewer's server gets to exit after SIGTERM, s.
WEB_STOP_S = 5.0


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``replay`` command."""
    p = sub.add_parser("replay", help="view, export, re-simulate or re-control a recording",
                       description=plain(__doc__))
    p.add_argument("rrd", type=Path, metavar="RUN.rrd", nargs="+",
                   help="the recording (two or more with --compare)")
    p.add_argument("--compare", action="store_true",
                   help="open one comparison of the runs: tracking, error and input overlaid, "
                        "results side by side")
    p.add_argument("--compare-out", type=Path, default=None, metavar="PATH.rrd",
                   help="where --compare writes the comparison recording "
                        "(default: a file in the system's temporary folder)")
    p.add_argument("--repair", nargs="?", type=Path, const=REPAIR_BESIDE, default=None,
                   metavar="OUT.rrd",
                   help="write a finished copy of an unfinished recording (default OUT: "
                        "RUN.repaired.rrd) with rerun's own reader and writer")
    p.add_argument("--web", action="store_true",
                   help=f"serve the web viewer on {WEB_BIND} and print its URL")
    p.add_argument("--web-port", type=port_number, default=9090, metavar="PORT",
                   help="HTTP port of the web viewer")
    p.add_argument("--grpc-port", type=port_number, default=9877, metavar="PORT",
                   help="gRPC port behind the web viewer")
    p.add_argument("--export", type=Path, default=None, metavar="OUT.csv|OUT.parquet",
                   help="write every signal as a column named <entity path>:<series key> "
                        "(default: no export)")
    p.add_argument("--resim", action="store_true",
                   help="re-simulate the recorded commands on the twin and report divergence")
    p.add_argument("--params", default=None, metavar="PRESET|FILE.toml",
                   help="plant for --resim (default: the recorded plant)")
    p.add_argument("--resim-out", type=Path, default=None, metavar="PATH.rrd",
                   help="re-simulation recording (default: RUN.resim.rrd)")
    p.add_argument("--controller", type=controller_spec, default=None,
                   metavar=CONTROLLER_METAVAR,
                   help="run this controller over the recorded states; compare commands "
                        "(default: none)")
    p.add_argument("--summary", type=Path, default=None, metavar="PATH.json",
                   help="write the --resim / --controller figures as JSON (default: none)")
    p.add_argument("--spawn", action="store_true",
                   help="open the viewer after --export/--resim/--controller")
    p.set_defaults(func=run_replay)
    return p


#: ``--repair`` without a path: write RUN.repaired.rrd beside RUN.rrd.
REPAIR_BESIDE = Path("RUN.repaired.rrd")


def port_number(text: str) -> int:
    """An argparse type: a TCP port, 1..65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 < value < 65536:
        raise argparse.ArgumentTypeError(f"must be in 1..65535, got {text!r}")
    return value


def viewer_command(paths: list[Path], *, web: bool = False, web_port: int = 9090,
                   grpc_port: int = 9877) -> list[str]:
    """The ``rerun`` command line that opens ``paths`` (native or web viewer)."""
    # rerun's servers bind 0.0.0.0 unless told otherwise
    cmd = [rerun_executable(), "--bind", WEB_BIND]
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
    """Execute ``heli2dof replay``; returns the exit status (errors: RecordingError,
    ParameterError, CommandError, printed by ``heli2dof``'s one error path)."""
    if args.compare:
        return _compare(args)
    if len(args.rrd) > 1:
        raise CommandError(f"{len(args.rrd)} recordings given: add --compare to compare them")
    args.rrd = args.rrd[0]
    for out, action in (("resim_out", "resim"), ("compare_out", "compare")):
        if getattr(args, out) is not None and not getattr(args, action):   # else ignored
            raise CommandError(f"--{out.replace('_', '-')} {getattr(args, out)}: is the "
                               f"output of --{action}: add --{action}")
    if args.summary is not None and not (args.resim or args.controller is not None):
        raise CommandError(f"--summary {args.summary}: holds the figures of --resim or "
                           "--controller: add one (alone it would hold the file's name only)")
    if args.export is not None and args.export.suffix.lower() not in (".csv", ".parquet"):
        raise CommandError(f"--export {args.export}: the format must be .csv or .parquet")
    kinds = {"export": None if args.export is None else args.export.suffix.lower()[1:],
             "summary": "json", "resim_out": "rrd"}
    for option, kind in kinds.items():
        if getattr(args, option) is not None:
            _not_an_input(getattr(args, option), [args.rrd], f"--{option.replace('_', '-')}")
            check_writable(getattr(args, option), f"--{option.replace('_', '-')}", kind=kind)
    if args.web:
        _check_ports_free(args.web_port, args.grpc_port)
    args.resim_params = _resim_params(args)
    if args.repair is not None:
        out = (args.rrd.with_suffix(".repaired.rrd") if args.repair == REPAIR_BESIDE
               else check_writable(args.repair, "--repair", kind="rrd"))
        repair_recording(args.rrd, out)
        print(f"repaired copy written: {out}")
        args.rrd = out
    # only re-simulation and re-control need the whole recording in memory; the summary
    # line, the export and the viewer read it a chunk at a time
    whole = args.resim or args.controller is not None
    with (nullcontext(load_recording(args.rrd)) if whole
          else stream_recording(args.rrd)) as recording:
        return _act(args, recording)


def _resim_params(args: argparse.Namespace) -> Any:
    """The plant of ``--resim --params`` (None: the recorded one), read before anything is
    printed; ``--params`` without ``--resim`` is refused (it would be ignored)."""
    if args.params is None:
        return None
    if not args.resim:
        raise CommandError(f"--params {args.params}: is the plant of --resim: add --resim "
                           "(viewing, --export and --controller use the recorded plant)")
    try:
        return load_params(args.params)
    except ParameterError as exc:
        raise CommandError(f"--params: {exc}") from None


def _act(args: argparse.Namespace, recording: Any) -> int:
    """What ``replay`` does with one recording (a whole one or a stream of it)."""
    outcome = recording.outcome or {}
    stop = outcome.get("stop_reason") or "none recorded (the writer was killed)"
    print(f"recording {args.rrd}: {counted(recording.n, 'step')}, controller "
          f"{recording.meta.get('controller')}, plant "
          f"{(recording.meta.get('plant') or {}).get('name')}, stop: {stop}")
    plugin = recording.meta.get("controller_plugin")
    if plugin:
        print("  " + _plugin_note(str(plugin)))
    summary: dict[str, Any] = {"recording": str(args.rrd)}
    to_view = [args.rrd]
    acted = args.repair is not None
    if args.export is not None:
        acted = True
        try:
            out = export_recording(recording, args.export)
        except ValueError as exc:
            raise CommandError(f"--export {args.export}: {exc}") from None
        print(f"exported {counted(len(recording.signal_names), 'signal')} x "
              f"{counted(recording.n, 'step')} to {out}")
    if args.resim:
        acted = True
        result = resimulate(recording, args.resim_params)
        body = result.summary()
        summary.update(body)
        print(f"re-simulation on '{body['params']}' against the recorded {body['compared_to']} "
              f"state, {counted(body['steps'], 'step')}")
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
        print(f"controller '{rc.controller}' over the recorded states: "
              f"{counted(rc.steps_run, 'step')}, "
              f"{rc.stop_reason}")
        print(f"  {'':<26} {'pitch':>12} {'yaw':>12}")
        print(f"  {'RMS |u_new - u_rec| [V]':<26} {_fmt(body['rms_command_difference_v'])}")
        print(f"  {'max |u_new - u_rec| [V]':<26} {_fmt(body['max_command_difference_v'])}")
    if args.summary is not None:
        write_output(args.summary, json.dumps(summary, indent=2) + "\n", "--summary")
        print(f"summary written to {args.summary}")
    if acted and not (args.spawn or args.web):
        return 0
    return _open_viewer(args, to_view)


def _compare(args: argparse.Namespace) -> int:
    """``--compare``: write the comparison recording of the runs and open it."""
    from twin.recording.compare import write_comparison

    if len(args.rrd) < 2:
        raise CommandError(f"--compare needs two or more recordings, got {len(args.rrd)}")
    given = [f"--{o.replace('_', '-')}" for o in ("export", "resim", "params", "resim_out",
                                                    "controller", "summary", "repair")
             if getattr(args, o) not in (None, False)]
    if given:
        raise CommandError(f"--compare only opens the viewer ({', '.join(given)} given): use "
                           "--export, --resim (--params, --resim-out), --controller, "
                           "--summary or --repair on one recording at a time")
    if args.web:
        _check_ports_free(args.web_port, args.grpc_port)
    out = args.compare_out
    if out is None:
        out = Path(tempfile.mkdtemp(prefix="heli2dof-compare-")) / "compare.rrd"
    else:
        _not_an_input(out, args.rrd, "--compare-out")
        check_writable(out, "--compare-out", kind="rrd")
    write_comparison(args.rrd, out)
    print(f"comparison of {len(args.rrd)} runs written to {out}")
    return _open_viewer(args, [out])


def _not_an_input(out: Path, inputs: list[Path], option: str) -> None:
    """Refuse an output path that is one of the recordings being read."""
    if any(Path(out).resolve() == Path(i).resolve() for i in inputs):
        raise CommandError(f"{option} {out}: is a recording being read: it would overwrite it")


def _open_viewer(args: argparse.Namespace, to_view: list[Path]) -> int:
    """Open ``to_view`` in the native viewer, or serve it with ``--web``."""
    cmd = viewer_command(to_view, web=args.web, web_port=args.web_port, grpc_port=args.grpc_port)
    if args.web:
        return serve_web(cmd, args.web_port, args.grpc_port, verbose=args.verbose > 0)
    if not has_display():   # the native viewer would retry for seconds, then fail
        raise CommandError(f"the rerun viewer needs a window and there is {NO_DISPLAY}: "
                           f"serve it instead: heli2dof replay "
                           f"{' '.join(str(p) for p in to_view)} --web")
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
    raise CommandError(f"the rerun viewer exited with status {code}"
                       f"{': ' + ' | '.join(tail) if tail else ''} (no display? serve it "
                       f"instead: heli2dof replay {' '.join(str(p) for p in to_view)} --web)")


def _plugin_note(path: str) -> str:
    """Whether a recording's plugin law can be found here (so that replay --controller can
    restore it with its recorded gains). Only its top-level package is looked up, never
    imported: the path comes from the file, and a recording only viewed or exported must not
    run a module it names (``antigravity:X`` opens a browser)."""
    import importlib.util

    top = path.partition(":")[0].partition(".")[0]
    try:
        found = bool(top) and importlib.util.find_spec(top) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        return (f"plugin law {path}: not importable here, so --controller cannot restore it "
                f"(No module named {top!r}); install its package (or put it on PYTHONPATH) "
                f"and run heli2dof replay RUN.rrd --controller {path}")
    return (f"plugin law {path}: importable (its package is found; not imported); heli2dof "
            f"replay RUN.rrd --controller {path} restores it with its recorded gains")


def _check_ports_free(*ports: int) -> None:
    """Raise CommandError naming the first of ``ports`` that is taken on the loopback."""
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((WEB_BIND, port))
            except OSError as exc:
                raise CommandError(f"{WEB_BIND}:{port} is in use ({exc.strerror}): choose "
                                   "another with --web-port / --grpc-port") from None


def _answers(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex((WEB_BIND, port)) == 0


def serve_web(cmd: list[str], web_port: int, grpc_port: int, *, verbose: bool = False) -> int:
    """Run the web viewer's server until it exits or we are stopped; returns the status.

    The URL is printed only once the server answers on ``web_port``; a server that exits
    first is an error. Ctrl-C, SIGTERM and SIGHUP (the CLI's stop signals) terminate the
    server and wait for it, so that its ports are free again when this returns. rerun's
    INFO logs are quieted (``RUST_LOG=warn``) unless ``verbose``.
    """
    env = dict(os.environ)
    if not verbose:
        env["RUST_LOG"] = "warn"
    try:
        proc = subprocess.Popen(cmd, env=env, start_new_session=True)
    except OSError as exc:
        raise CommandError(f"cannot start the rerun web viewer ({cmd[0]}): {exc}") from None
    try:
        deadline = time.monotonic() + WEB_STARTUP_S
        while not _answers(web_port):
            code = proc.poll()
            if code is not None:
                raise CommandError(f"the rerun web viewer exited with status {code} before "
                                   f"serving {WEB_BIND}:{web_port}")
            if time.monotonic() > deadline:
                raise CommandError(f"the rerun web viewer did not answer on "
                                   f"{WEB_BIND}:{web_port} within {WEB_STARTUP_S:g} s")
            time.sleep(0.05)
        print(f"serving the web viewer at {web_url(web_port, grpc_port)}  (Ctrl-C to stop)",
              flush=True)
        return proc.wait()
    finally:
        stop_process_group(proc)


def stop_process_group(proc: subprocess.Popen) -> None:
    """Terminate ``proc`` and everything it started (the ``rerun`` script runs the viewer
    binary as a child: both share ``proc``'s session), kill them if they linger, and reap
    ``proc``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break  # the whole group is gone
        try:
            proc.wait(timeout=WEB_STOP_S)
        except subprocess.TimeoutExpired:
            continue
        try:  # the script is gone; give its children the same time
            deadline = time.monotonic() + WEB_STOP_S
            while time.monotonic() < deadline:
                os.killpg(proc.pid, 0)
                time.sleep(0.05)
        except ProcessLookupError:
            break
    proc.poll()
