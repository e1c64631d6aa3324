"""heli2dof validate LOG: re-run a rig's closed-loop experiment on its twin, with the same law.

LOG is a closed-loop log of a rig (a recording of this project, CSV or MAT) that holds the
references its controller followed. validate runs the same controller (--controller, with
--gain / --gains), with the same references, from the log's first sample and at the log's
sample rate, through simulate's path (safety layer, encoders, limits), on the twin of
--params (whose physics timestep is kept: the log's period must be a whole number of it).
It prints, per axis, the fit and RMS error of the angles and the voltages, a table of every
reference step (overshoot, settling time, steady-state error, rig beside twin) and the mean
voltage of each hold phase. A twin that breaches or stops is reported as such, compared up
to the stop. Exit status 0 when the twin's run completed, 1 when it stopped early.

Examples:

    heli2dof validate aero_pd.csv --params aero.toml --controller my_lab.laws:PD \\
        --columns time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,\\
    psi=yaw_angle,pitch_ref=pitch_ref,yaw_ref=yaw_ref --report out/ --summary v.json
    heli2dof validate RUN.rrd --params fitted.toml --controller pid --rrd overlay.rrd
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from twin.cli.parsing import (
    CONTROLLER_METAVAR,
    CommandError,
    check_writable,
    controller_help,
    controller_spec,
    non_negative_int,
    plain,
    write_output,
)
from twin.text import counted

__all__ = ["add_parser", "run_validate"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``validate`` command."""
    p = sub.add_parser("validate", help="re-run a rig's closed-loop log on the twin and "
                                        "compare", description=plain(__doc__))
    p.add_argument("log", type=Path, metavar="LOG",
                   help="closed-loop log: .rrd (this project), .csv or .mat (with --columns)")
    p.add_argument("--params", required=True, metavar="PRESET|FILE.toml",
                   help="the twin's parameters (e.g. heli2dof calibrate's fitted file)")
    p.add_argument("--nominal", default=None, metavar="PRESET|FILE.toml",
                   help="the controller's model (default: --params)")
    p.add_argument("--controller", type=controller_spec, required=True,
                   metavar=CONTROLLER_METAVAR, help=controller_help("the rig's law"))
    p.add_argument("--gain-set", default=None, metavar="NAME",
                   help="named gain set of the law (default: as simulate)")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE.toml",
                   help="gains from a TOML file of top-level key = value pairs")
    p.add_argument("--gain", action="append", default=[], metavar="KEY=VALUE",
                   help="one gain, repeatable, applied last")
    p.add_argument("--columns", default=None, metavar="MAP",
                   help="CSV/MAT columns: time=COL,Vp=COL,Vy=COL,theta=COL,psi=COL and the "
                        "references pitch_ref=COL,yaw_ref=COL (optional pitch_ref_rate, "
                        "yaw_ref_rate, pitch_ref_accel, yaw_ref_accel); -COL flips a sign, "
                        "COL:deg declares degrees")
    p.add_argument("--no-backlash", action="store_true",
                   help="twin without gear slack (a direct-drive rig such as the AERO)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the law's generator")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="write report.md, angles.png, voltages.png, the overlay and the "
                        "twin's recordings here (default: none)")
    p.add_argument("--summary", type=Path, default=None, metavar="PATH.json",
                   help="write the summary as JSON (keys: docs/validation.md)")
    p.add_argument("--rrd", type=Path, default=None, metavar="PATH",
                   help="the overlay recording: the rig's log and the twin's run in one "
                        "compare view (default: DIR/overlay.rrd with --report, else none)")
    p.set_defaults(func=run_validate)
    return p


def _gains(args: argparse.Namespace, params_name: str) -> tuple[str, dict[str, Any],
                                                                 dict[str, Any]]:
    """The law's gains as simulate resolves them."""
    from controllers import GainError
    from twin.cli import simulate

    parser = argparse.ArgumentParser(add_help=False)
    sim = simulate.add_parser(parser.add_subparsers())
    ns = sim.parse_args(["--controller", args.controller])
    for key in ("gain_set", "gains", "gain", "seed"):
        setattr(ns, key, getattr(args, key))
    try:
        return simulate.resolve_gains(ns, params_name)
    except GainError as exc:
        raise CommandError(str(exc)) from None


def run_validate(args: argparse.Namespace) -> int:
    """Execute ``heli2dof validate``; returns the exit status."""
    _check_outputs(args)
    setup = _set_up(args)
    overlay = args.rrd or (args.report / "overlay.rrd" if args.report is not None else None)
    with tempfile.TemporaryDirectory(prefix="heli2dof-validate-") as tmp:
        folder = args.report if args.report is not None else Path(tmp)
        twin_rrd = folder / "twin.rrd" if overlay is not None else None
        result, cmp, summary = _run_and_compare(args, setup, twin_rrd, folder)
        files = _write_overlay(setup["log"], setup["plant"], folder, twin_rrd, overlay,
                               keep=args.report is not None)
        if args.report is not None:
            files.update(_write_report(args, cmp, setup["log"]))
        summary["files"] = files
        if args.report is not None:
            _write_report_md(args.report / "report.md", summary)
    if setup["other_law"]:
        print(setup["other_law"], file=sys.stderr)
    _print(summary)
    if args.summary is not None:
        from controllers.base import json_ready

        write_output(args.summary, json.dumps(json_ready(summary), indent=2) + "\n",
                     "--summary")
        print(f"summary written to {args.summary}")
    return 1 if result.stopped_early else 0


def _set_up(args: argparse.Namespace) -> dict[str, Any]:
    """The parameters, the log, the twin's plant and the controller's nominal one, the law
    built with its gains, and the run's metadata; a usage error names the option."""
    from controllers.registry import controller_entry
    from twin.calibration.logs import LogError
    from twin.plant.params import ParameterError, load_params
    from twin.run.scenario import run_metadata
    from twin.validation.logs import read_closed_loop_log
    from twin.validation.validate import SampledReference, ValidationError, validation_plant

    option = "--params"   # the option a refusal names: --nominal's file is --nominal's
    try:
        fitted = load_params(args.params)
        option = "--nominal"
        nominal_file = fitted if args.nominal is None else load_params(args.nominal)
    except ParameterError as exc:
        raise CommandError(f"{option}: {exc}") from None
    gain_set, gains, overrides = _gains(args, nominal_file.name)
    try:
        log = read_closed_loop_log(args.log, fitted, columns=args.columns)
    except LogError as exc:
        raise CommandError(str(exc)) from None
    option = "--params"
    try:
        plant = validation_plant(fitted, log.period)
        option = "--nominal"
        nominal = (plant if args.nominal is None
                   else validation_plant(nominal_file, log.period))
    except (ValidationError, ParameterError) as exc:
        raise CommandError(f"{option}: {exc}") from None
    entry = controller_entry(args.controller)
    try:
        controller = entry.build(nominal.model(), plant.control_period,
                                 rng=np.random.default_rng(args.seed), **gains)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"--controller {args.controller}: {exc}") from None
    reference = SampledReference(log.period, log.y_d, log.yd_dot, log.yd_ddot, str(log.path))
    meta = run_metadata(controller=controller, plant=plant, nominal=nominal,
                        reference=reference, duration=log.n * log.period,
                        rig_uri=f"sim: (validate {log.path.name})",
                        backlash=not args.no_backlash, seed=args.seed, gain_set=gain_set,
                        gain_overrides=overrides)
    meta["lock"] = log.log.lock
    meta["validate"] = {"log": str(log.path)}
    return {"log": log, "plant": plant, "entry": entry, "controller": controller, "meta": meta,
            "other_law": _other_law(log, args.controller, controller, entry)}


def _other_law(log: Any, spec: str, controller: Any, entry: Any) -> str | None:
    """The warning, where LOG, a recording of this project, names the law that ran it and
    ``--controller`` is another: validate then compares two laws, not the twin with the rig
    (``validate pid.rrd --controller smc`` said nothing of it). Said with the results (an
    error stays the one line)."""
    recorded = (log.recorded_by or {}).get("controller") or ""
    if not recorded or recorded in {spec, str(getattr(controller, "name", "")), entry.name}:
        return None
    return (f"heli2dof validate: warning: {log.path} was run by {recorded}, and --controller "
            f"is {spec}: the twin runs another law than the log's, so the comparison "
            "measures the two laws' difference as much as the twin's")


def _check_outputs(args: argparse.Namespace) -> None:
    """Every output can be written, before the run."""
    for option in ("summary", "rrd"):
        if getattr(args, option) is not None:
            if getattr(args, option).resolve() == args.log.resolve():
                raise CommandError(f"--{option} {getattr(args, option)}: is the LOG being "
                                   "validated: it would overwrite it")
            check_writable(getattr(args, option), f"--{option}",
                           kind="json" if option == "summary" else "rrd")
    if args.report is not None:
        if args.report.exists() and not args.report.is_dir():
            raise CommandError(f"--report {args.report}: exists and is not a folder")
        check_writable(args.report / "report.md", "--report")


def _run_and_compare(args: argparse.Namespace, setup: dict[str, Any], twin_rrd: Path | None,
                     folder: Path) -> tuple[Any, Any, dict[str, Any]]:
    """Run the law on the twin through the log (recorded to ``twin_rrd`` if given) and
    compare it with the log: the run's result, the comparison and the summary."""
    from twin.run.loop import summarize
    from twin.run.scenario import scenario_k_a
    from twin.validation.validate import compare, run_twin

    log, plant, entry, meta = setup["log"], setup["plant"], setup["entry"], setup["meta"]
    controller = setup["controller"]
    backlash = not args.no_backlash
    sink = None
    if twin_rrd is not None:
        from twin.recording.recorder import recorder_for_cli

        folder.mkdir(parents=True, exist_ok=True)
        sink = recorder_for_cli(rrd_path=twin_rrd, model_params=plant)
    result = run_twin(controller, plant, log, backlash=backlash, sink=sink, meta=meta)
    body = summarize(result, scenario_k_a(controller), tracks=entry.tracks)
    cmp = compare(log, result, plant, backlash=backlash)
    cmp.twin["outcome"] = body.get("outcome")
    summary: dict[str, Any] = {
        "log": str(log.path), "params": str(args.params),
        "structure": getattr(plant, "structure", "ideal"),
        "controller": args.controller, "controller_plugin": entry.plugin,
        "gains": meta.get("gains"), "sample_rate_hz": plant.control_rate_hz,
        "physics_substeps": plant.physics_substeps, "backlash": backlash,
        "initial_state": log.log.initial_state.tolist(), **cmp.figures}
    source = summary["log_source"]
    if source["kind"] != "file":
        source["same_params_and_law"] = (source.get("params") == plant.name
                                         and source.get("controller") == args.controller)
    return result, cmp, summary


def _write_overlay(log: Any, plant: Any, folder: Path, twin_rrd: Path | None,
                   overlay: Path | None, *, keep: bool) -> dict[str, str | None]:
    """The rig's log as a recording and the overlay of it with the twin's; the files
    written (the two recordings named too when ``keep``: they are in the report's
    folder)."""
    files: dict[str, str | None] = {}
    if overlay is not None and twin_rrd is not None:
        from twin.validation.report import write_overlay, write_rig_recording

        rig_rrd = write_rig_recording(log, plant, folder / "rig_log.rrd")
        write_overlay(rig_rrd, twin_rrd, overlay)
        files["overlay"] = str(overlay)
        if keep:
            files["twin_recording"] = str(twin_rrd)
            files["rig_recording"] = str(rig_rrd)
    return files


def _write_report(args: argparse.Namespace, cmp: Any, log: Any) -> dict[str, str | None]:
    """The report's figures (none without matplotlib); the files, report.md named (it is
    written once the summary is whole)."""
    from twin.validation.report import write_figures

    files: dict[str, str | None] = {}
    try:
        for png in write_figures(cmp, args.report, f"{args.controller} on "
                                 f"{args.params}: {log.path.name}"):
            files[png.stem] = str(png)
    except ImportError:
        print("no figures: matplotlib is not installed (pip install "
              "\"heli2dof[figures]\")")
    except OSError as exc:   # written whole: an earlier figure there is kept
        raise CommandError(f"--report {args.report}: cannot write a figure: "
                           f"{exc.strerror or exc} (an earlier one is left as it was)") from None
    files["report"] = str(args.report / "report.md")
    return files


def _write_report_md(path: Path, summary: dict[str, Any]) -> None:
    """``report.md``, written beside and renamed when whole
    (:func:`~twin.recording.replay.written_whole`): a failure or Ctrl-C in the write keeps
    an earlier report there as it was.

    Raises
    ------
    CommandError
        Naming ``--report`` and the file, if it cannot be written.
    """
    from twin.recording.replay import written_whole
    from twin.validation.report import report_markdown

    text = report_markdown(summary)
    try:
        with written_whole(path) as part:
            part.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise CommandError(f"--report {path}: cannot write it: {exc.strerror or exc} (an "
                           "earlier report there is left as it was)") from None


def _print(summary: dict[str, Any]) -> None:
    from twin.validation.report import source_text, start_text, tables_text

    twin = summary["twin"]
    print(f"\nvalidate {summary['log']}: {summary['controller']} on {summary['params']} "
          f"({summary['structure']}), {counted(summary['samples'], 'sample')} at "
          f"{summary['sample_rate_hz']:g} Hz")
    if twin["stopped_early"]:
        print(f"  the twin STOPPED at {twin['stopped_at_s']:.3f} s: {twin['stop_reason']}"
              + (" (constraint breach)" if twin["breached"] else "")
              + "; compared up to the stop")
    else:
        print("  the twin's run completed")
    for line in (source_text(summary), start_text(summary)):
        if line is not None:
            print(f"  {line}")
    takeoff = summary.get("takeoff")
    if takeoff:
        def fits(axes: dict[str, Any]) -> str:
            vals = [axes[ax]["angle_fit_pct"] for ax in ("pitch", "yaw")]
            return " / ".join("-" if v is None else f"{v:.1f}" for v in vals)

        print(f"  the rig took off from rest: a transition of "
              f"{counted(takeoff['samples'], 'sample')} "
              f"({takeoff['duration_s']:.3f} s); angle fit pitch / yaw [%]: transition "
              f"{fits(takeoff['axes'])}, scenario {fits(takeoff['scenario_axes'])}")
    print()
    for line in tables_text(summary):
        print(f"  {line}" if line else "")
    for key, path in (summary.get("files") or {}).items():
        print(f"{key}: {path}")
