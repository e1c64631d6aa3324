"""``heli2dof sweep``: a Monte Carlo robustness sweep of one controller over many drawn rigs.

The controller keeps the nominal model (``--params``); each run's rig draws its plant
constants within ``±--perturb``, its backlash within ``±--backlash-spread``, its initial
angles within ``±--initial-spread`` rad, and gets ``--noise`` rad of encoder noise. The runs
go through MuJoCo's batch engine on this machine (``--backend local``) or on a Ray cluster
(``--backend ray``); the same seed gives the same table either way. The output folder holds
``runs.parquet`` (one row per run), ``summary.json`` / ``summary.md``, ``plots/`` and the
worst runs as ``worst/run-NNNNN.rrd``; an interrupted sweep resumes from it.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from controllers import REFERENCE_NAMES
from controllers.registry import REGISTRY
from twin.cli.parsing import (
    CONTROLLER_METAVAR,
    CommandError,
    batched_controller_spec,
    check_writable_dir,
    run_steps,
)
from twin.plant.params import PRESET_NAMES
from twin.run.scenario import PAPER_DURATION_S
from twin.text import counted
from twin.versions import install_hint

#: The built-in laws with a batched form (a sweep runs these and any plugin law).
SWEEP_CONTROLLERS = tuple(name for name, e in REGISTRY.items() if e.batch is not None)

__all__ = ["add_parser", "run_sweep_command", "run_tune_command", "spec_from_args",
           "SweepProgress"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``sweep`` command."""
    p = sub.add_parser("sweep", help="Monte Carlo robustness sweep over drawn rigs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", type=batched_controller_spec, required=True,
                   metavar=CONTROLLER_METAVAR,
                   help=f"control law: {', '.join(SWEEP_CONTROLLERS)}, or a plugin law "
                        "(installed entry point or package.module:Class)")
    add_spread_arguments(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default sweeps/<controller>-<params>[-<gain set>]-n<N>-"
                        "seed<S>[-<digest of other non-default settings>])")
    p.add_argument("--record-worst", type=int, default=3, metavar="K",
                   help="re-run the K worst runs as .rrd recordings (default 3)")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sweep_command)
    add_tune_parser(sub)
    return p


def add_spread_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments ``sweep`` and ``tune`` share: the spread, the runs and the backend."""
    from twin.sweep.backends import BACKEND_NAMES

    p.add_argument("--params", default="paper", metavar="PRESET|FILE.toml",
                   help=f"nominal parameters: {', '.join(PRESET_NAMES)} or a TOML file")
    p.add_argument("--perturb", type=float, default=0.2, metavar="F",
                   help="plant constants drawn within ±F of nominal (default 0.2)")
    p.add_argument("--backlash-spread", type=float, default=0.0, metavar="F",
                   help="kappa, B1, B2 drawn within ±F of nominal (default 0)")
    p.add_argument("--initial-spread", type=float, default=0.0, metavar="RAD",
                   help="initial pitch and yaw drawn within ±RAD (default 0)")
    p.add_argument("--noise", type=float, default=0.0, metavar="RAD",
                   help="encoder-angle noise standard deviation, rad (default 0)")
    p.add_argument("-n", "--n", type=int, default=1000, help="number of runs (default 1000)")
    p.add_argument("--duration", type=float, default=PAPER_DURATION_S, metavar="S",
                   help=f"length of each run, s, at most {MAX_SWEEP_RUN_S:g} (default "
                        f"{PAPER_DURATION_S:g})")
    p.add_argument("--reference", choices=REFERENCE_NAMES, default="paper",
                   help="reference trajectory y_d")
    p.add_argument("--gain-set", default=None, metavar="NAME",
                   help="named gain set of the law (default, as simulate: the set tuned for "
                        "the nominal parameters if the law has one)")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE.toml",
                   help="gains from a TOML file of key = value pairs (e.g. heli2dof tune's)")
    p.add_argument("--gain", action="append", default=[], metavar="KEY=VALUE",
                   help="one gain, repeatable, applied last")
    p.add_argument("--seed", type=int, default=0, help="sweep seed (default 0)")
    p.add_argument("--batch-size", type=int, default=1024, metavar="B",
                   help="runs per batch of the batch engine (default 1024: the batched "
                        "loop's per-step work is shared by more rigs)")
    p.add_argument("--backend", choices=BACKEND_NAMES, default="local",
                   help="where the rigs run")
    p.add_argument("--address", default=None, metavar="RAY_ADDRESS",
                   help="Ray cluster address (--backend ray; default a local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, metavar="N",
                   help="CPUs of a local Ray (default all)")


def _gains(args: argparse.Namespace) -> dict[str, Any]:
    """The law's gains as ``simulate`` resolves them (gain set, ``--gains``, ``--gain``): on
    ``simulate``'s own defaults for every option this command does not have."""
    from controllers.base import json_ready
    from twin.cli import simulate
    from twin.plant.params import ParameterError, load_params

    try:
        name = load_params(args.params).name
    except ParameterError as exc:
        raise ValueError(f"--params: {exc}") from None
    parser = argparse.ArgumentParser(add_help=False)
    sim = simulate.add_parser(parser.add_subparsers())
    ns = sim.parse_args(["--controller", args.controller])
    for key in ("gain_set", "gains", "gain", "seed", "params"):
        setattr(ns, key, getattr(args, key))
    _, gains, _ = simulate.resolve_gains(ns, name)
    return json_ready(gains)


def spec_from_args(args: argparse.Namespace, gains: dict[str, Any] | None = None) -> Any:
    """The :class:`~twin.sweep.sampling.SweepSpec` of the parsed arguments."""
    from twin.sweep.sampling import SweepSpec

    return SweepSpec(controller=args.controller, params=str(args.params), perturb=args.perturb,
                     backlash_spread=args.backlash_spread, initial_spread=args.initial_spread,
                     noise=args.noise, n=args.n, duration=args.duration, seed=args.seed,
                     reference=args.reference,
                     gains=_gains(args) if gains is None else gains,
                     batch_size=args.batch_size)


class SweepProgress:
    """A one-line progress bar on stderr: runs done, and the current batch's steps."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled = enabled
        self.total = total
        self.done = 0
        self.t0 = time.perf_counter()

    def batch(self, done: int, total: int, _size: int) -> None:
        self.done = done
        self._draw(0.0)

    def step(self, k: int, n: int) -> None:
        self._draw((k + 1) / n)

    def _draw(self, frac_batch: float) -> None:
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        elapsed = time.perf_counter() - self.t0
        sys.stderr.write(f"\r[{bar:<30}] {self.done}/{counted(self.total, 'run')}  batch "
                         f"{100 * frac_batch:5.1f}%  {elapsed:7.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _error(command: str, message: str) -> int:
    print(f"heli2dof {command}: error: {message}", file=sys.stderr)
    return 2


def period_of(spec: Any) -> float:
    """The control period of a sweep's rigs, s."""
    return spec.nominal().control_period


def _why(fig: Any) -> str:
    """Why a tune trial is infeasible, naming only the constraints it broke."""
    why = []
    if fig.bad_runs:
        why.append(f"{fig.bad_runs} of the runs breached or stopped early")
    if fig.sat_excess > 0.0:
        from twin.sweep.tune import SATURATION_LIMIT

        worst = 100 * (fig.sat_excess + SATURATION_LIMIT)
        why.append(f"clamped on {worst:.1f} % of a run's steps (at most "
                   f"{100 * SATURATION_LIMIT:g} % allowed)")
    return ", ".join(why) or "infeasible"


def _have_matplotlib() -> bool:
    """Whether matplotlib imports (checked before a sweep, not after its runs)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def default_out(args: argparse.Namespace, command: str = "sweep") -> Path:
    """A command's default output folder:
    ``<command>s/<controller>-<params>[-<gain set>]-n<N>-seed<S>[-<digest>]``.

    For ``sweep``, the 8-hex digest of its settings is appended when any of them (spreads,
    noise, duration, reference, gains, batch size) differs from the defaults, so that another
    sweep gets its own folder and the same command finds its folder again to resume. (A
    ``tune`` study extends itself in its folder instead.)
    """
    import hashlib
    import json

    stem = Path(str(args.params)).stem
    name = f"{str(args.controller).rsplit(':', 1)[-1]}-{stem}"   # a plugin: its class
    if args.gain_set:
        name += f"-{args.gain_set}"
    name += f"-n{args.n}-seed{args.seed}"
    if command != "sweep":
        return Path(f"{command}s") / name
    mine = spec_from_args(args).to_dict()
    defaults = argparse.ArgumentParser(add_help=False)
    add_spread_arguments(defaults)
    base = defaults.parse_args([])
    for key in ("controller", "params", "n", "seed", "gain_set"):
        setattr(base, key, getattr(args, key))
    if mine != spec_from_args(base).to_dict():
        text = json.dumps(mine, sort_keys=True, default=str)
        name += "-" + hashlib.sha256(text.encode()).hexdigest()[:8]
    return Path(f"{command}s") / name


#: Longest run of a sweep or a tuning trial, s (``--duration``): an hour of rig time per
#: run. ``sweep --duration 1e9`` ran 1e12 control steps per rig, printing nothing; a long
#: run of one rig is ``heli2dof simulate``'s.
MAX_SWEEP_RUN_S = 3600.0


def check_run_length(spec: Any) -> int:
    """The control steps of one of ``spec``'s runs; raises ``CommandError`` (via
    :func:`run_steps`: more than a run counts) or ``ValueError`` naming ``--duration`` beyond
    :data:`MAX_SWEEP_RUN_S`."""
    steps = run_steps(spec.duration, period_of(spec))
    if spec.duration > MAX_SWEEP_RUN_S:
        raise ValueError(
            f"--duration {spec.duration:g} s is longer than a sweep's run may be "
            f"({MAX_SWEEP_RUN_S:g} s): {steps:.3g} control steps per rig, "
            f"{steps * spec.n:.3g} rig-steps for {counted(spec.n, 'run')} (a long run of "
            "one rig: heli2dof simulate --duration)")
    return steps


def check_initial_spread(spec: Any) -> None:
    """``ValueError`` naming ``--initial-spread`` if it draws initial pitches past the
    nominal rig's pitch stops: such a rig starts outside the safety envelope and every one
    of them stops at step 0 (``--initial-spread 10`` stopped 7 of 8 runs so, the summary
    saying only "stopped early: 7")."""
    nominal = spec.nominal()
    reach = min(-nominal.pitch_min, nominal.pitch_max)
    if spec.initial_spread > reach:
        raise ValueError(
            f"--initial-spread {spec.initial_spread:g} rad draws initial pitches up to "
            f"±{spec.initial_spread:g} rad, past the pitch stops of {nominal.name} "
            f"([{nominal.pitch_min:.4g}, {nominal.pitch_max:.4g}] rad): those rigs would "
            f"start outside the safety envelope and stop at step 0; at most {reach:.4g} rad "
            f"({math.degrees(reach):.1f} deg)")


def stop_tally(table: Path) -> str | None:
    """One line on the runs of ``table`` (runs.parquet) that stopped early, by reason (the
    text before its first colon) with the first such run's reason and its step, or None."""
    import pyarrow.parquet as pq

    rows = pq.read_table(table, columns=["index", "steps", "stopped_early",
                                         "stop_reason"]).to_pylist()
    stopped = [r for r in rows if r["stopped_early"]]
    if not stopped:
        return None
    kinds: dict[str, list[dict[str, Any]]] = {}
    for r in stopped:
        kinds.setdefault(str(r["stop_reason"] or "?").split(":", 1)[0], []).append(r)
    parts = [f"{kind} {len(rs)} (run {rs[0]['index']} at step {rs[0]['steps']}: "
             f"{rs[0]['stop_reason']})" for kind, rs in sorted(kinds.items())]
    return (f"{len(stopped)} of {counted(len(rows), 'run')} stopped early: "
            + "; ".join(parts))


#: Memory a run takes as the sweep ends, bytes: its row of runs.parquet read whole (632 B
#: in Arrow, 78 columns) and as a Python dict (4.05 kB; tracemalloc of Table.to_pylist on
#: 10 000 rows of a pid sweep's table), rounded up. -n 1e12 went on to list 1e9 batches
#: (700 MB after 20 s, growing) and no sweep of more runs than memory holds can finish.
SWEEP_RUN_BYTES = 5 * 1024


def _beyond_memory(n: int) -> str | None:
    """Why a sweep of ``n`` runs cannot finish on this machine's memory, or None."""
    from twin.run.runlog import available_memory

    have = available_memory()
    need = n * SWEEP_RUN_BYTES
    if have is None or need <= have:
        return None
    return (f"--n {n}: the sweep's run table needs {need / 2**30:,.1f} GiB of memory as it "
            f"ends (about {SWEEP_RUN_BYTES // 1024} KiB a run) and {have / 2**30:,.1f} GiB "
            f"is available: at most {have // SWEEP_RUN_BYTES:,} runs here (split the sweep "
            "by --seed)")


def run_sweep_command(args: argparse.Namespace) -> int:
    """Execute ``heli2dof sweep``; returns the exit status."""
    from twin.plant.params import ParameterError
    from twin.sweep.backends import BackendError
    from twin.sweep.runner import run_sweep
    from twin.sweep.store import SweepFolderError

    try:
        spec = spec_from_args(args)
        check_run_length(spec)   # --duration 1e308, 1e9
        check_initial_spread(spec)   # --initial-spread 10: every rig past the stops
        if args.num_cpus is not None and args.num_cpus < 1:
            raise ValueError(f"--num-cpus must be >= 1, got {args.num_cpus}")
        out = args.out or default_out(args)
    except (ValueError, OSError) as exc:
        return _error("sweep", str(exc))
    if args.record_worst < 0:
        return _error("sweep", f"--record-worst must be >= 0, got {args.record_worst}")
    too_many = _beyond_memory(spec.n)
    if too_many:
        return _error("sweep", too_many)
    if not args.no_plots and not _have_matplotlib():
        return _error("sweep", "the plots need matplotlib, which is not installed: "
                      f"{install_hint('figures')}, "
                      "or pass --no-plots")
    check_writable_dir(Path(out), "--out")   # last: it makes the folder
    try:   # a folder of another sweep is refused before "resuming in" is said of it
        from twin.sweep.store import SweepStore

        SweepStore(out, spec)
    except SweepFolderError as exc:
        return _error("sweep", str(exc))
    progress = SweepProgress(not args.quiet and sys.stderr.isatty(), spec.n)
    parts = sorted((Path(out) / "parts").glob("batch-*.parquet"))
    if parts and not args.quiet:   # the same command into the same folder resumes
        print(f"sweep: resuming in {out}: {len(parts)} finished batches kept, running the "
              "missing ones", file=sys.stderr)
    try:
        outcome = run_sweep(spec, out, backend=args.backend, address=args.address,
                            num_cpus=args.num_cpus, record_worst=args.record_worst,
                            plots=not args.no_plots, on_batch=progress.batch,
                            step_progress=progress.step if args.backend == "local" else None)
    except (SweepFolderError, BackendError, ParameterError) as exc:
        progress.close()
        return _error("sweep", str(exc))
    except KeyboardInterrupt:
        progress.close()
        print(f"interrupted: the finished batches are in {out}; run the same command again "
              "to resume", file=sys.stderr)
        return 130
    progress.close()
    agg = outcome.aggregate
    from twin.sweep.report import aggregate_markdown

    print(aggregate_markdown(agg))
    session = agg["this_session"]
    if session["runs"]:
        print(f"this session: {counted(session['runs'], 'run')} in {session['wall_s']:.1f} s "
              f"({session['rig_runs_per_s']:.2f} rig-runs/s, backend {args.backend})")
    print(f"table: {outcome.table}\nsummary: {outcome.summary_json}, {outcome.summary_md}")
    tally = stop_tally(outcome.table)
    if tally:
        print(f"heli2dof sweep: {tally}", file=sys.stderr)
    if outcome.plots:
        print(f"plots: {outcome.plots[0].parent}/ ({len(outcome.plots)} PNG)")
    for path in outcome.recordings:
        print(f"worst run: {path}   (heli2dof replay {path})")
    bad = [c for c in outcome.rerun_checks if not c["reproduced"]]
    if bad:
        for c in bad:
            print(f"heli2dof sweep: error: run {c['index']} re-run alone differs from its row: "
                  + "; ".join(c["differences"]), file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------------- tune
TUNE_DOC = """``heli2dof tune``: search a controller's gains for the lowest p95 error over a spread.

Every trial runs the same Monte Carlo sweep (the arguments of ``heli2dof sweep``) with the
trial's gains; the goal is the lowest p95 over runs of the peak tracking error, subject to
zero constraint breaches (and no early stop) in every run, and commands within the voltage
limits (clamped on at most 1 % of the steps of any run). Optuna's TPE sampler proposes the
gains; every trial is stored in ``OUT/study.db`` (an interrupted study resumes), and the best
feasible set is written to ``OUT/best_gains.toml`` for ``heli2dof simulate --gains``.
"""


def add_tune_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``tune`` command."""
    p = sub.add_parser("tune", help="constrained gain tuning over a parameter spread (Optuna)",
                       description=TUNE_DOC, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", type=batched_controller_spec, required=True,
                   metavar=CONTROLLER_METAVAR,
                   help=f"control law: {', '.join(SWEEP_CONTROLLERS)}, or a plugin law "
                        "(its tune_space, else a decade around each positive gain)")
    add_spread_arguments(p)
    p.set_defaults(n=32, duration=10.0)
    p.add_argument("--trials", type=int, default=40, help="trials to add (default 40)")
    p.add_argument("--study", default="tune", metavar="NAME", help="study name in the storage")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default tunes/<controller>-<params>-n<N>-seed<S>)")
    p.add_argument("--quiet", action="store_true", help="no line per trial")
    p.set_defaults(func=run_tune_command)
    return p


def run_tune_command(args: argparse.Namespace) -> int:
    """Execute ``heli2dof tune``; returns the exit status."""
    setup = _tune_setup(args)
    if isinstance(setup, int):
        return setup
    spec, out, space = setup
    if not args.quiet:   # the defaults are hours of work on a lab PC: say so up front
        print(f"tune: {counted(args.trials, 'trial')} of {counted(spec.n, 'rig')} x "
              f"{spec.duration:g} s "
              f"({args.trials * spec.n * spec.duration / period_of(spec):,.0f} rig-steps); "
              "the time of the whole study follows the first trial; Ctrl-C keeps every "
              "finished trial", flush=True)
    study = _run_study(args, spec, out, space)
    if isinstance(study, int):
        return study
    return _report_study(args, spec, out, study)


def _tune_setup(args: argparse.Namespace) -> tuple[Any, Path, Any] | int:
    """The sweep spec, the output folder (checked writable) and the search space; or the
    exit status of a usage error, explained."""
    from twin.sweep.tune import SEARCH_SPACES, plugin_search_space

    try:
        spec = spec_from_args(args)
        check_run_length(spec)   # --duration 1e308, 1e9
        check_initial_spread(spec)   # --initial-spread 10: every rig past the stops
        if args.trials < 1:
            raise ValueError(f"--trials must be >= 1, got {args.trials}")
        if args.num_cpus is not None and args.num_cpus < 1:
            raise ValueError(f"--num-cpus must be >= 1, got {args.num_cpus}")
        out = args.out or default_out(args, "tune")
    except (ValueError, OSError) as exc:
        return _error("tune", str(exc))
    try:
        import optuna  # noqa: F401
    except ImportError:
        return _error("tune", f"tune needs Optuna: {install_hint('tune')}")
    space = SEARCH_SPACES.get(args.controller) or plugin_search_space(args.controller)
    if not space:
        return _error("tune", f"--controller {args.controller}: no gain to search (a plugin "
                              "declares tune_space, or positive float/pair gains)")
    try:  # study.db and best_gains.toml: writable before the first trial
        check_writable_dir(out, "--out")
    except CommandError as exc:
        return _error("tune", str(exc))
    return spec, out, space


def _trial_printer(args: argparse.Namespace) -> Any:
    """``on_trial(number, gains, figures)`` for the study: one line per trial, and after the
    first one the time the whole study will take (nothing with ``--quiet``)."""
    t_start = time.monotonic()

    def report(number: int, gains: dict[str, Any], fig: Any) -> None:
        if not args.quiet:
            state = "feasible" if fig.feasible else f"infeasible ({_why(fig)})"
            print(f"trial {number:3d}: {fig.objective:8.4f} deg  {state}  {_fmt(gains)}",
                  flush=True)
            if number == 0 and args.trials > 1:
                took = time.monotonic() - t_start
                total = took * args.trials
                eta = f"{total:.0f} s" if total < 90 else f"{total / 60:.0f} min"
                print(f"tune: the first trial took {took:.0f} s: the "
                      f"{counted(args.trials, 'trial')} "
                      f"take about {eta}", flush=True)

    return report


def _run_study(args: argparse.Namespace, spec: Any, out: Path, space: Any) -> Any:
    """The Optuna study, run (or resumed) in ``out/study.db``, the law's current gains as
    its first trial; an int is the exit status of a backend error or Ctrl-C."""
    from twin.sweep.backends import BackendError
    from twin.sweep.tune import evaluate_gains, tune

    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    report = _trial_printer(args)

    def evaluate(gains: dict[str, Any]) -> Any:
        return evaluate_gains(spec, gains, backend=args.backend, address=args.address,
                              num_cpus=args.num_cpus)

    ray_started = False
    try:
        if args.backend == "ray":   # one Ray for every trial (the backend then reuses it)
            from twin.sweep.backends import start_ray

            ray_started = start_ray(args.address, args.num_cpus)
        return tune(space, evaluate, n_trials=args.trials, storage=storage,
                    study_name=args.study, seed=args.seed, baseline=spec.gains,
                    on_trial=report)
    except BackendError as exc:
        return _error("tune", str(exc))
    except KeyboardInterrupt:
        print(f"interrupted: the finished trials are in {out / 'study.db'}; run the same "
              "command again to resume", file=sys.stderr)
        return 130
    finally:
        if ray_started:
            import ray

            ray.shutdown()


def _report_study(args: argparse.Namespace, spec: Any, out: Path, study: Any) -> int:
    """Print the current and the best feasible gains and write ``best_gains.toml``;
    the exit status (1: no feasible trial)."""
    from twin.sweep.tune import TUNE_OBJECTIVE, best_feasible, write_gains_file

    best = best_feasible(study)
    print(f"\nstudy {args.study!r} in {out / 'study.db'}: "
          f"{counted(len(study.trials), 'trial')}; "
          f"objective {TUNE_OBJECTIVE}")
    base = [t for t in study.trials if t.user_attrs.get("baseline")]
    if base and base[0].value is not None:
        feasible = all(c <= 0 for c in base[0].user_attrs.get("constraints", (1,)))
        print(f"  current gains: {base[0].value:.4f} deg "
              f"({'feasible' if feasible else 'infeasible'})  {_fmt(base[0].user_attrs['gains'])}")
    if best is None:
        print("  no feasible trial: no gains file written")
        return 1
    path = write_gains_file(out / "best_gains.toml", args.controller, best.user_attrs["gains"],
                            header=[f"study {args.study!r}, trial {best.number}: "
                                    f"{TUNE_OBJECTIVE} = {best.value:.4f}",
                                    f"sweep: {json_line(spec.to_dict())}"])
    print(f"  best feasible: trial {best.number}, {best.value:.4f} deg  "
          f"{_fmt(best.user_attrs['gains'])}\n  gains file: {path}")
    return 0


def _fmt(gains: dict[str, Any]) -> str:
    def num(v: Any) -> str:
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        return f"{v:.4g}"

    return " ".join(f"{k}={num(v)}" for k, v in gains.items())


def json_line(data: dict[str, Any]) -> str:
    """``data`` as one line of JSON."""
    import json

    return json.dumps(data, separators=(",", ":"))
