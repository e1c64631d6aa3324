"""heli2dof simulate: run a controller on a rig (the twin by default) and summarise.

With no arguments it runs the paper's scenario: ANNIBOCC on the paper preset, backlash
on, 1 kHz, 25 s, writing a recording under runs/. Every argument is checked before the
run starts. Ctrl-C, SIGTERM and SIGHUP stop the run safely: the rig is disarmed, the
summary printed (and written with --summary), the recording closed; the exit status is
then 128 + the signal's number (130, 143, 129).

Examples:

    heli2dof simulate --params quanser-heli --controller lqr
    heli2dof simulate --realtime --spawn          # watch the twin live, at wall-clock pace
    heli2dof simulate --rig udpout:127.0.0.1:14560 --summary run.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers import (
    CONTROLLER_NAMES,
    REFERENCE_NAMES,
    REGISTRY,
    GainError,
    controller_entry,
    make_reference,
)
from controllers.annibocc import DEFAULT_K_A
from controllers.excitation import EXCITATIONS
from controllers.gains import load_gains_file, parse_assignment
from twin.cli.parsing import (
    CONTROLLER_METAVAR,
    CommandError,
    check_writable,
    controller_help,
    controller_spec,
    finite_float,
    ipv6_problem,
    non_negative_int,
    plain,
    positive_number,
    run_steps,
    viewer_address,
    write_output,
)
from twin.cli.stop_signals import exit_status, signal_name
from twin.hal import open_rig
from twin.hal.base import RigError
from twin.plant.model_builder import LOCKS
from twin.plant.params import PRESET_NAMES, HeliParams, ParameterError, load_params
from twin.recording.display import summary_rows
from twin.recording.recorder import FLUSH_INTERVAL_S
from twin.run.loop import RunResult, run_closed_loop, summarize
from twin.run.metrics import COMPLETED, default_max_missed
from twin.run.pacing import WallClockPacer
from twin.run.scenario import PAPER_DURATION_S, run_metadata, scenario_k_a
from twin.run.takeoff import (
    START_FROM,
    TAKEOFF_ACCEL_RAD_S2,
    TAKEOFF_MIN_S,
    TAKEOFF_RATE_RAD_S,
    TakeOffPlanner,
)
from twin.text import counted

__all__ = ["add_parser", "run_simulate", "build_summary", "print_summary"]

RBF_INPUTS = ("raw", "normalised")
#: URI prefix of the in-process twin (twin.hal.uri registers it): no signing, no own clock.
SIM_SCHEME = "sim:"
#: how twin.hal's errors about a rig URI's form begin (parse_uri, open_rig's options)
URI_FORM_ERRORS = ("bad MAVLink URI", "unsupported MAVLink URI", "unsupported rig URI",
                   "unknown rig URI option", "rig URI option", "unknown quanser rig",
                   "malformed quanser URI")


def k_a_bound(text: str) -> float:
    """An argparse type: one ANNIBOCC output-error bound, in (0, pi/2) rad."""
    value = finite_float(text)
    if not 0.0 < value < math.pi / 2:
        raise argparse.ArgumentTypeError(f"must be in (0, pi/2) rad, got {text!r}")
    return value


def flush_seconds(text: str) -> float:
    """An argparse type: the recorder's flush period, in (0, 60] s."""
    value = positive_number(text)
    if value > 60.0:
        raise argparse.ArgumentTypeError(f"must be <= 60 s, got {text!r}")
    return value


#: Longest ``--link-timeout``, s: a lockstep rig's owner-loss stop (``LOCKSTEP_OWNER_LOSS_S``,
#: docs/mavlink.md "Timing constants"). By then a living rig has ended the session and says
#: so; resending longer only waits on a dead one (``--link-timeout 1e308`` hung for ever).
MAX_LINK_TIMEOUT_S = 10.0


def link_timeout(text: str) -> float:
    """An argparse type: the lockstep link timeout, a finite number of s in
    (0, MAX_LINK_TIMEOUT_S]."""
    value = positive_number(text)
    if value > MAX_LINK_TIMEOUT_S:
        raise argparse.ArgumentTypeError(
            f"must be at most {MAX_LINK_TIMEOUT_S:g} s, a lockstep rig's owner-loss stop (by "
            f"then the rig has ended the session), got {text!r}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``simulate`` command."""
    p = sub.add_parser("simulate", help="run a controller on the twin or a rig",
                       description=plain(__doc__))
    _add_run_arguments(p)
    _add_rig_arguments(p)
    _add_law_arguments(p)
    _add_output_arguments(p)
    # main() sets its signal guard; validate and sweep parse with this parser too
    p.set_defaults(func=run_simulate, stop_guard=None, command="simulate")
    return p


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    """What runs: the law, the plant, the controller's model, the length, the reference."""
    p.add_argument("--controller", type=controller_spec, default=CONTROLLER_NAMES[0],
                   metavar=CONTROLLER_METAVAR, help=controller_help())
    p.add_argument("--params", default="paper", metavar="PRESET|FILE.toml",
                   help=f"plant parameters: {', '.join(PRESET_NAMES)} or a TOML file "
                        "(heli2dof presets --show NAME prints a template)")
    p.add_argument("--nominal", default=None, metavar="PRESET|FILE.toml",
                   help="the controller's model (default: the --params plant)")
    p.add_argument("--duration", type=positive_number, default=PAPER_DURATION_S, metavar="S",
                   help="run length in s, finite and > 0")
    p.add_argument("--reference", choices=REFERENCE_NAMES, default="paper",
                   help="reference trajectory y_d")


def _add_rig_arguments(p: argparse.ArgumentParser) -> None:
    """Where it runs: the rig, its link, the take-off, real time, the twin's slack."""
    p.add_argument("--rig", default="sim:", metavar="URI",
                   help="sim: (the in-process twin), udpout:HOST:PORT, udpin:HOST:PORT, "
                        "tcp:HOST:PORT or a serial device")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file of a MAVLink --rig, never the key itself "
                        "(default: unsigned)")
    p.add_argument("--link-timeout", type=link_timeout, default=None, metavar="S",
                   help="lockstep MAVLink rig: resend a command for this long before the "
                        f"link counts as lost (default 2, at most {MAX_LINK_TIMEOUT_S:g}: the "
                        "rig's own owner-loss stop)")
    p.add_argument("--max-latency-ms", type=positive_number, default=None, metavar="MS",
                   help="real-time MAVLink rig: stop once a round trip exceeds this "
                        "(default: no bound)")
    p.add_argument("--start-from", choices=START_FROM, default="rest",
                   help="rest: take off from the pose the rig reports, along a transition "
                        f"(a quintic, peak rate {TAKEOFF_RATE_RAD_S:g} rad/s and "
                        f"acceleration {TAKEOFF_ACCEL_RAD_S2:g} rad/s^2, at least "
                        f"{TAKEOFF_MIN_S:g} s) to the reference's start, then the whole "
                        "scenario; none when the pose is already there (sim:, a lockstep "
                        "rig); zero: the scenario at once, whatever the pose (default: rest)")
    p.add_argument("--max-missed", type=non_negative_int, default=None, metavar="N",
                   help="samples a run may miss (a real-time host that fell behind its rig) "
                        "and still be 'completed'; one more stops the run (RealTimeOverrun) "
                        "with the outcome 'degraded' (exit 1) (default: 0 in lockstep and on "
                        "sim:, 0.1 %% of the steps against a real-time rig)")
    p.add_argument("--allow-remote", action="store_true",
                   help="permit a listening --rig URI (udpin:) on a non-loopback address")
    p.add_argument("--realtime", action="store_true",
                   help="pace sim: at wall-clock time (a 25 s run takes 25 s), for watching "
                        "live with --spawn")
    p.add_argument("--no-backlash", action="store_true", help="twin without gear slack")


def _add_law_arguments(p: argparse.ArgumentParser) -> None:
    """The law's gains and generator, the excitation's profile, the clamped axis."""
    p.add_argument("--k-a", type=k_a_bound, nargs=2, default=None, metavar=("PITCH", "YAW"),
                   help="output-error bound per axis, rad, each in (0, pi/2) (the gain k_a "
                        f"of a law that has one; default: {' '.join(map(str, DEFAULT_K_A))})")
    p.add_argument("--rbf-input", choices=RBF_INPUTS, default=None,
                   help="network input: as printed (raw) or normalised (the gain rbf_input "
                        "of a law that has one; default: the gain set's)")
    p.add_argument("--gain-set", default=None, metavar="NAME",
                   help="named gain set of the law ("
                        + "; ".join(f"{e.name}: {', '.join(e.gain_sets)}"
                                    for e in REGISTRY.values() if len(e.gain_sets) > 1)
                        + "; default: the set tuned for the nominal parameters if the law has "
                        "one, else its defaults)")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE.toml",
                   help="gains from a TOML file of top-level key = value pairs (applied "
                        "over the gain set; default: none)")
    p.add_argument("--gain", action="append", default=[], metavar="KEY=VALUE",
                   help="one gain, repeatable, applied last (e.g. --gain c1=[40,7.07] "
                        "--gain adaptive_law=as_printed); keys: the law's gains dataclass "
                        "(default: none)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of every random generator")
    p.add_argument("--excitation", choices=EXCITATIONS, default=None,
                   help="profile of --controller excitation (its gain excitation; default: "
                        "steps)")
    p.add_argument("--amplitude", type=float, nargs=2, default=None, metavar=("VP", "VY"),
                   help="excitation amplitude per channel, V (the gain amplitude)")
    p.add_argument("--offset", type=float, nargs=2, default=None, metavar=("VP", "VY"),
                   help="excitation offset per channel, V (the gain offset)")
    p.add_argument("--lock", choices=LOCKS, default=None,
                   help="axis clamped during the run (the twin clamps it; clamp a lab rig "
                        "by hand); stored in the recording (default: none)")


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    """The recording, the live viewer, the summary and the progress bar."""
    p.add_argument("--rrd", type=Path, default=None, metavar="PATH",
                   help="recording path (default: runs/<controller>-<params>-<time>.rrd, "
                        "-2, -3, ... appended for runs started in the same second)")
    p.add_argument("--no-rrd", action="store_true", help="do not write a recording")
    p.add_argument("--flush-interval", type=flush_seconds, default=FLUSH_INTERVAL_S,
                   metavar="S",
                   help="write the recording to disk this often, s: a killed run loses at "
                        "most about this much")
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer live")
    p.add_argument("--connect", type=viewer_address, default=None, metavar="ADDR",
                   help="stream live to a running viewer, e.g. "
                        "rerun+http://127.0.0.1:9876/proxy (default: none)")
    p.add_argument("--summary", type=Path, default=None, metavar="PATH.json",
                   help="also write the summary as JSON here (default: print only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolve_gains(args: argparse.Namespace, params_name: str
                  ) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """``(gain set, constructor keywords, overrides)`` of the chosen law, checked.

    The gain set (``--gain-set``, else the law's default for ``params_name``), then
    ``--gains FILE.toml``, ``--k-a`` / ``--rbf-input``, and each ``--gain KEY=VALUE`` in
    order; every value is checked by the law's gains dataclass.

    Raises
    ------
    GainError
        Unknown gain set or key, or a value of the wrong type, shape or range (the message
        names the key and the file or option).
    """
    entry = controller_entry(args.controller)
    set_name, base = entry.gain_set(args.gain_set, params_name)
    if "seed" in entry.gains.field_names():   # a law's own seed gain follows --seed
        base = {**base, "seed": args.seed}
    entry.gains.from_mapping(base, source=f"gain set {set_name}", law=entry.name)
    overrides: dict[str, Any] = {}
    layers: list[tuple[str, dict[str, Any]]] = []
    if args.gains is not None:
        layers.append((str(args.gains), load_gains_file(args.gains)))
    for option, key, value in (("--k-a", "k_a", args.k_a),
                               ("--rbf-input", "rbf_input", args.rbf_input),
                               # the excitation law's options (validate and sweep parse
                               # their namespace with this command's parser: all present)
                               ("--excitation", "excitation", args.excitation),
                               ("--amplitude", "amplitude", args.amplitude),
                               ("--offset", "offset", args.offset)):
        if value is not None:
            if key not in entry.gains.field_names():
                raise GainError(f"{option}: controller {entry.name} has no gain {key}")
            layers.append((option, {key: value}))
    notes = []
    for text in args.gain:
        key, value = parse_assignment(text)
        raw = text.partition("=")[2].strip()
        if isinstance(value, list) and not raw.startswith("["):   # said, not silent
            notes.append(f"--gain {text} read as the array {key}={json.dumps(value)} "
                         f"(write {key}=[{raw}] to say so)")
        layers.append((f"--gain {text}", {key: value}))
    for source, data in layers:
        entry.gains.from_mapping(data, source=source, base={**base, **overrides},
                                 law=entry.name)
        overrides.update(data)
    for note in notes:   # once the gains are valid: an error stays the one line
        print(f"heli2dof {args.command}: note: {note}",
              file=sys.stderr)
    gains = entry.gains.from_mapping(overrides, source="the gains", base=base, law=entry.name)
    return set_name, gains.as_dict(), overrides


class _Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        frac = (k + 1) / n
        bar = "#" * int(30 * frac)
        elapsed = time.perf_counter() - self.t0
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  {elapsed:6.1f} s")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def default_rrd_path(controller: str, params: str) -> Path:
    """``runs/<controller>-<params>-<YYYYmmdd-HHMMSS>.rrd`` under the working directory (a
    run takes the first free one of it, ``-2``, ``-3``, ...: :func:`claim_free_path`)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    law = controller.rsplit(":", 1)[-1]   # a plugin's import path: its class name
    return Path("runs") / f"{law}-{Path(params).stem}-{stamp}.rrd"


def claim_free_path(path: Path) -> Path:
    """``path``, else ``STEM-2.rrd``, ``STEM-3.rrd``, ...: the first name that does not
    exist, created empty at once (``O_EXCL``), so that runs started in the same second (a
    shell loop over seeds, runs in parallel) never write one file: the default name has a
    resolution of one second, and the second run overwrote the first's recording."""
    for k in itertools.count(1):
        candidate = path if k == 1 else path.with_name(f"{path.stem}-{k}{path.suffix}")
        try:
            os.close(os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        except FileExistsError:
            continue
        return candidate
    raise AssertionError("unreachable")


def _load(option: str, spec: str) -> HeliParams:
    try:
        return load_params(spec)
    except ParameterError as exc:
        raise CommandError(f"{option}: {exc}") from None


def _check_arguments(args: argparse.Namespace) -> None:
    """The checks that need more than one option; raise CommandError before any run."""
    is_sim = args.rig.startswith(SIM_SCHEME)
    problem = ipv6_problem(args.rig)
    if problem is not None:
        raise CommandError(f"--rig {args.rig}: {problem}")
    if is_sim and args.signing_key_file is not None:
        raise CommandError(f"--signing-key-file: the rig {args.rig!r} takes no signing key "
                           "(only MAVLink rigs sign their traffic)")
    for option, value in (("--link-timeout", args.link_timeout),
                          ("--max-latency-ms", args.max_latency_ms),
                          ("--allow-remote", args.allow_remote or None)):
        if is_sim and value is not None:
            raise CommandError(f"{option}: the rig {args.rig!r} has no MAVLink link (the "
                               "option is a MAVLink rig's)")
    if args.realtime and not is_sim:
        raise CommandError(f"--realtime paces sim: only; the rig {args.rig!r} keeps its own "
                           "clock")
    if args.no_rrd and args.rrd is not None:
        raise CommandError("--rrd and --no-rrd contradict each other")
    if (args.rrd is not None and args.summary is not None
            and args.rrd.resolve() == args.summary.resolve()):
        raise CommandError(f"--summary {args.summary}: is the --rrd path: the summary would "
                           "overwrite the recording")


#: Disk a recording takes per control step, bytes: 0.85-0.97 kB measured on 5 s runs of
#: each built-in law (rerun 0.41, the default signals and 3D rig), rounded up.
RRD_BYTES_PER_STEP = 1100
#: Disk a recording takes before its first step, bytes: the static rig (meshes), blueprint
#: and metadata, 371-372 kB measured on one-step runs of paper, quanser-heli and
#: quanser-aero (rerun 0.41), rounded up. A short run onto a nearly full disk passed the
#: check without it and filled the disk.
RRD_FIXED_BYTES = 512 * 1024


def _gib(n: float) -> str:
    if n < 2**20:
        return f"{n / 2**10:,.0f} KiB"
    return f"{n / 2**30:,.1f} GiB" if n >= 2**30 else f"{n / 2**20:,.0f} MiB"


def _check_room(duration: float, period: float, rrd_path: Path | None,
                keep_log: bool = True) -> None:
    """Refuse, before the run, a duration whose run log would not fit in memory or whose
    recording would not fit on its disk, with what it needs and what there is. A tracking
    run streams its log (``keep_log`` False: a few chunks, whatever the duration), so only
    its recording grows with the duration: on disk."""
    from twin.run.runlog import available_memory, run_log_bytes

    steps = run_steps(duration, period)
    need = {"memory": run_log_bytes(steps, keep=keep_log)}
    have = {"memory": available_memory()}
    if rrd_path is not None:
        need["disk"] = RRD_FIXED_BYTES + steps * RRD_BYTES_PER_STEP
        have["disk"] = shutil.disk_usage(rrd_path.parent).free
    short = [k for k in need if have[k] is not None and need[k] > have[k]]
    if short:
        what = "; ".join(f"{k}: needs {_gib(need[k])}, {_gib(have[k])} "
                         f"{'available' if k == 'memory' else 'free in ' + str(rrd_path.parent)}"
                         for k in short)
        raise CommandError(f"--duration {duration:g} s ({counted(steps, 'step', fmt='{:,}')} at "
                           f"{1 / period:g} Hz) does not fit: {what} ("
                           + (f"a run log holds {run_log_bytes(1)} B and " if keep_log else
                              f"the streamed run log holds {_gib(run_log_bytes(1, False))}, ")
                           + f"a recording {RRD_FIXED_BYTES // 1024} KiB and about "
                             f"{RRD_BYTES_PER_STEP} B a step)")


def run_simulate(args: argparse.Namespace) -> int:
    """Execute ``heli2dof simulate``; returns the exit status.

    Everything a user can get wrong (options, parameter files, gains, the rig URI, output
    paths) is checked before the rig is opened; the errors are :class:`CommandError`,
    ParameterError or RigError, which ``heli2dof`` prints as one line with status 2.
    """
    _check_arguments(args)
    plant = _load("--params", args.params)
    nominal = plant if args.nominal is None else _load("--nominal", args.nominal)
    controller, gain_set, overrides = _build_controller(args, plant, nominal)
    reference = make_reference(args.reference)
    rrd_path = None
    if not args.no_rrd:
        rrd_path = check_writable(args.rrd or default_rrd_path(args.controller, args.params),
                                  "--rrd", kind="rrd")
    if args.summary is not None:
        check_writable(args.summary, "--summary", kind="json")
    # a tracking run's log streams (bounded memory); an open-loop one keeps its arrays for
    # the excitation figures (spectra of the whole run)
    keep_log = not controller_entry(args.controller).tracks
    _check_room(args.duration, plant.control_period, rrd_path, keep_log)
    # every output checked: only now is the rig opened (a MAVLink rig's session begins)
    try:
        rig = open_rig(args.rig, params=plant, backlash=not args.no_backlash,
                       signing_key_file=args.signing_key_file,
                       allow_remote=args.allow_remote, link_timeout=args.link_timeout,
                       max_latency=None if args.max_latency_ms is None
                       else 1e-3 * args.max_latency_ms, lock=args.lock)
    except RigError as exc:   # a URI's form (it names the value): name the option too
        if str(exc).startswith(URI_FORM_ERRORS):
            raise CommandError(f"--rig: {exc}") from None
        raise
    except ParameterError as exc:   # sim:NAME's own set (--params was read above)
        raise CommandError(f"--rig {args.rig}: {exc}") from None
    if args.realtime:
        rig = WallClockPacer(rig)
    meta = run_metadata(controller=controller, plant=plant, nominal=nominal,
                        reference=reference, duration=args.duration, rig_uri=args.rig,
                        backlash=not args.no_backlash, seed=args.seed, gain_set=gain_set,
                        gain_overrides=overrides)
    meta["lock"] = args.lock
    if rrd_path is not None and args.rrd is None:   # the default name, claimed at the start
        rrd_path = claim_free_path(rrd_path)
    sink = _sink(args, plant, rig, rrd_path)
    result = _run(args, controller, rig, reference, sink, meta, keep_log)
    guard = args.stop_guard   # twin.cli.main's signal guard
    if guard is not None:
        guard.hold()  # a signal from here on must not cut the summary short
    if result.steps == 0 and result.error is not None and exit_status(result.error) is None:
        raise CommandError(f"{result.error} (the run did not start"
                           + (f"; recording with the stop record: {rrd_path})"
                              if rrd_path is not None else ")"))
    summary = _summary(args, result, controller, rig)
    cut = _recording_cut_short(args, rrd_path)
    print_summary(summary, None if cut else rrd_path)
    if args.summary is not None:
        write_output(args.summary, json.dumps(summary, indent=2) + "\n", "--summary")
        print(f"summary written to {args.summary}")
    if cut:
        raise CommandError(cut)
    status = exit_status(result.error) if result.stop_reason == "interrupted" else None
    if status is not None:
        return status
    if guard is not None and guard.received is not None:
        return guard.status(0)
    return 0 if summary["outcome"] == COMPLETED else 1


def _build_controller(args: argparse.Namespace, plant: HeliParams, nominal: HeliParams
                      ) -> tuple[Any, str, dict[str, Any]]:
    """The law with its resolved gains, on the nominal model; and the gain set's name and
    the overrides, for the run's metadata."""
    try:
        gain_set, gains, overrides = resolve_gains(args, nominal.name)
    except GainError as exc:
        raise CommandError(str(exc)) from None
    rng = np.random.default_rng(args.seed)
    try:
        controller = controller_entry(args.controller).build(
            nominal.model(), plant.control_period, rng=rng, **gains)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"--controller {args.controller}: {exc}") from None
    return controller, gain_set, overrides


def _sink(args: argparse.Namespace, plant: HeliParams, rig: Any,
          rrd_path: Path | None) -> Any:
    """The recorder (file, live viewer or both) with the rig's link quality, or None."""
    if rrd_path is None and not args.spawn and not args.connect:
        return None
    from twin.recording.recorder import FOOTER_MAX_S, recorder_for_cli

    sink = recorder_for_cli(rrd_path=rrd_path, spawn=args.spawn, connect=args.connect,
                            model_params=plant, flush_interval_s=args.flush_interval,
                            footer=args.duration <= FOOTER_MAX_S)   # bounded memory
    return _LinkQualitySink(sink, rig)


def _recording_cut_short(args: argparse.Namespace, rrd_path: Path | None) -> str | None:
    """Why the recording the run wrote is unfinished, or None: a file planned with a footer
    (``FOOTER_MAX_S``) whose writer could not end it (rerun logs the failure, a full disk or
    a file size limit, and raises nothing)."""
    from twin.recording.recorder import FOOTER_MAX_S
    from twin.recording.replay import has_footer

    if rrd_path is None or args.duration > FOOTER_MAX_S or has_footer(rrd_path):
        return None
    free = shutil.disk_usage(rrd_path.parent).free
    size = rrd_path.stat().st_size if rrd_path.is_file() else 0
    return (f"--rrd {rrd_path}: the recording is unfinished: its writer failed after "
            f"{_gib(size)} ({_gib(free)} free on its disk); "
            f"`heli2dof replay {rrd_path} --repair` writes a finished copy of every "
            "complete chunk")


def _run(args: argparse.Namespace, controller: Any, rig: Any, reference: Any, sink: Any,
         meta: dict[str, Any], keep_log: bool) -> RunResult:
    """The closed loop, with the progress bar and the take-off the options ask for."""
    progress = _Progress(enabled=not args.quiet and sys.stderr.isatty())
    try:
        return run_closed_loop(controller, rig, reference, args.duration, sink=sink,
                               meta=meta, progress=progress,
                               takeoff=TakeOffPlanner() if args.start_from == "rest"
                               else None, max_missed=args.max_missed, stop_on_missed=True,
                               keep_log=keep_log)
    except BaseException as exc:   # Ctrl-C included: the recording says why, then re-raise
        if sink is not None:  # failed before the first step: a valid file, with the reason
            sink.abandon(meta, exc)
        raise
    finally:
        progress.done()


def _summary(args: argparse.Namespace, result: RunResult, controller: Any,
             rig: Any) -> dict[str, Any]:
    """The run's summary, judged against its missed-sample budget, with the link's
    quality where the rig reports one."""
    real_time = not rig.lockstep   # sim: and lockstep rigs: no clock
    max_missed = (result.missed_budget if result.missed_budget is not None
                  else default_max_missed(result.steps, real_time) if args.max_missed is None
                  else args.max_missed)
    summary = build_summary(result, controller=args.controller, params=args.params,
                            nominal=args.nominal or args.params,
                            k_a=scenario_k_a(controller), max_missed=max_missed,
                            tracks=controller_entry(args.controller).tracks)
    link = rig.link_quality()
    if link is not None:
        summary["link"] = link
    return summary


class _LinkQualitySink:
    """Passes everything to the recorder (a :class:`~twin.recording.recorder.Recorder`),
    and logs the rig's link quality (round trips, loss, resends; a rig with a link) into
    the recording as ``meta/link`` when the run ends."""

    def __init__(self, sink: Any, rig: Any) -> None:
        self.sink, self.rig = sink, rig

    def start(self, meta: dict[str, Any], runlog: Any) -> None:
        self.sink.start(meta, runlog)

    def update(self, n: int) -> None:
        self.sink.update(n)

    def __getattr__(self, name: str) -> Any:  # abandon(), rec, ... of the recorder
        return getattr(self.sink, name)

    def finish(self, result: Any) -> None:
        link = self.rig.link_quality()
        if link is not None:
            import rerun as rr

            self.sink.rec.log("meta/link", rr.AnyValues(link_json=json.dumps(link)), static=True)
        self.sink.finish(result)


def build_summary(result: RunResult, *, controller: str, params: str, nominal: str,
                  k_a: np.ndarray, max_missed: int = 0, tracks: bool = True
                  ) -> dict[str, Any]:
    """The ``--summary`` JSON document (``outcome``: see :func:`twin.run.loop.summarize`)."""
    body = summarize(result, k_a, max_missed=max_missed, tracks=tracks)
    head = {"controller": controller, "params": str(params), "nominal": str(nominal),
            "gain_set": result.meta.get("gain_set"),
            "gain_overrides": result.meta.get("gain_overrides")}
    extra = {"stop_signal": signal_name(result.error),
             "control_period_s": result.period,
             "gains": result.meta.get("gains"),
             "backlash": result.meta.get("backlash"),
             "rig": result.meta.get("rig"),
             "controller_settings": result.meta.get("controller_settings"),
             "git_commit": result.meta.get("git_commit"),
             # which loop ran the steps: "compiled" (twin/run/compiled.py) or "python"
             "loop": result.meta.get("loop")}
    return {**head, **body, **extra}


def _gain_set_text(s: dict[str, Any]) -> str:
    """``NAME`` of the gain set, with the gains changed over it (``--gains``, ``--gain``)."""
    over = s.get("gain_overrides") or {}
    extra = ", ".join(f"{k}={json.dumps(v)}" for k, v in over.items())
    return f"{s.get('gain_set')}" + (f" + {extra}" if extra else "")


def print_summary(s: dict[str, Any], rrd_path: Path | None) -> None:
    """Human-readable table of a summary."""
    rows = [
        ("controller", s["controller"], ""),
        ("gain set", _gain_set_text(s), ""),
        ("plant / nominal", f"{s['params']} / {s['nominal']}", ""),
        ("rig", f"{s.get('rig')}  backlash {'on' if s.get('backlash') else 'off'}  "
                f"{1.0 / s['control_period_s']:.6g} Hz", ""),
        ("duration", f"{s['duration_s']:.3f} s ({counted(s['steps'], 'step')})", ""),
        ("stop", "completed" if not s["stopped_early"] else s["stop_reason"]
         + (f" ({s['stop_signal']})" if s.get("stop_signal") else ""), ""),
        ("outcome", s.get("outcome", COMPLETED), ""),
    ]
    tk = s.get("takeoff")
    if tk and tk["steps"]:
        pose = ", ".join(f"{math.degrees(v):.1f}" for v in tk["from_pose_rad"])
        rows.append(("take-off", f"from [{pose}] deg over {tk['duration_s']:.2f} s "
                                 f"({counted(tk['steps'], 'step')}, peak rate "
                                 f"{tk['peak_rate_rad_s']:.2f} rad/s): max |error| "
                                 f"{max(tk['max_abs_error_rad']):.4f} rad, "
                                 f"{counted(tk['constraint_breaches'], 'breach', 'breaches')}"
                                 + ("" if tk["completed"] else ", not completed"), ""))
    print()
    for name, value, _ in rows:
        print(f"  {name:<24} {value}")
    ex = s.get("excitation")
    w = 12 if ex is None else 16
    print(f"  {'':<24} {'pitch':>{w}} {'yaw':>{w}}")
    if ex is not None:   # an open-loop profile: judged as an experiment, not as tracking
        from twin.run.excitation import excitation_rows

        for name, pitch, yaw in excitation_rows(ex):
            print(f"  {name:<24} {pitch:>16} {yaw:>16}")
        if ex["time_at_stops_s"] is not None:
            print(f"  {'time at the pitch stops':<24} {ex['time_at_stops_s']:.2f} s "
                  f"({100 * ex['stops_fraction']:.1f} % of the run)")
    else:
        for name, pitch, yaw in summary_rows(s):  # the results panel's table too
            print(f"  {name:<24} {pitch:>12} {yaw:>12}")
        print(f"  {'constraint breaches':<24} {s['constraint_breaches']}")
    loop = f" ({s['loop']} loop)" if s.get("loop") else ""
    print(f"  {'wall time':<24} {s['wall_s']:.2f} s{loop}")
    link = s.get("link")
    if link and link.get("rtt_samples"):
        print(f"  {'link round trip':<24} p50 {link['rtt_p50_ms']:.3f} ms  p99 "
              f"{link['rtt_p99_ms']:.3f} ms  max {link['rtt_max_ms']:.3f} ms  "
              f"({link['mode']}, {link['resends']} resends, loss "
              f"{100 * link['loss_fraction']:.2f} %)")
    if rrd_path is not None:
        print(f"\nrecording: {rrd_path}\n  view it: heli2dof replay {rrd_path}"
              f"   (or: rerun {rrd_path})")
