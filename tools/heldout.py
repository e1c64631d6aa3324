"""Held-out checks of unit F's published file: the project's own commands as an outside judge.

Issue 19 is judged on logs of real units the project does not hold. This tool asks the same
question of the logs it does hold (``../shared/data/aero``, unit F; docs/calibration.md
section 9, "Held-out checks"): every fit runs ``heli2dof calibrate`` and every score
``heli2dof calibrate --score-only`` (open-loop logs) or ``heli2dof validate`` (the closed-loop
PD log, never fitted), as subprocesses under ``nice -n 10``, one at a time. It prints each
command, then one markdown table: fit % per log and axis for every variant.

Variants (``--variants``, comma list):

- ``none``: the parameter file as it is (``--params``), scored on every log;
- ``loo-LOG``: fitted on the other open-loop logs from ``--params`` (the docs' joint
  command, one log left out), then scored on all; LOG is ``pp`` (pitch pulse), ``yp`` (yaw
  pulse), ``zf`` (zero-voltage free swing) or ``zl`` (zero-voltage spin-down);
- ``alone-LOG``: LOG alone fitted from ``--params`` (a lab's new log: a preset such as
  ``quanser-aero`` or the published file as the start), then scored on all;
- ``split-LOG``: LOG alone fitted on its first part, ``--holdout`` (default 0.5) of it kept
  out (``heli2dof calibrate --holdout``), then scored on all; rows ``LOG-first`` and
  ``LOG-tail`` are calibrate's own figures for the fitted part and the kept-out tail (the
  row ``LOG`` is the whole log, re-simulated from its start);
- ``main-LOG``: only the main rotor's constants (``MAIN_ROTOR``: its forward thrust,
  reverse/forward ratio and drag) fitted from ``--params`` on the pitch pulse and LOG
  (``--fit``), everything else held; ``main-cl`` gives the file the main rotor's drag that
  the closed-loop log's yaw balance asks (no open-loop log observes it).

``alone-cl``, ``split-cl`` and ``main-cl`` fit the closed-loop PD log as an open-loop log
of the judged kind (both axes free, both rotors driven; the applied voltages as the inputs,
columns ``time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle``). Every column
also scores that log replayed open loop (row ``cl-ol``, ``calibrate --score-only``) beside
``validate``'s closed loop (row ``cl``). Each fitted column ends with the fit's wall and
process CPU time (s) and the 1-minute load average before and after it.

The tables of docs/calibration.md section 9 were fitted from the earlier published file,
``docs/calibration/quanser-aero-unitF-equaldrag.toml`` (pass it as ``--params`` to reproduce
them); for the present published file the closed-loop log is not held out (its main-rotor
scale, x 1.3, came from that log replayed open loop).

Fits are cached in ``--work`` (by variant and base file; default ``heldout`` in the
system's temporary folder): ``--refit`` runs them again.
A single-log fit takes 2-4 min on the shared 2-core machine (the closed-loop log's 30 s
about 9 min, 170 s CPU), a three-log ``loo-*`` fit about 16 min (load 7-12); ``none``
takes under a minute. The default set takes about 8 min.

``python tools/heldout.py judged ...`` is the other check: synthetic logs of the judged kind
(2-DOF open loop, both rotors driven) written from plausible unit F files and fitted from
the preset with the README's command (``tools/heldout_judged.py``).

Usage::

    python tools/heldout.py [--params docs/calibration/quanser-aero-unitF.toml]
        [--variants none,split-zf,split-pp,alone-cl,split-cl,main-cl] [--holdout 0.5]
        [--data ../shared/data/aero] [--work DIR] [--refit] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"


@dataclass(frozen=True)
class OpenLoopLog:
    """One of unit F's open-loop logs, as docs/calibration.md section 9 fits it."""

    key: str
    file: str
    lock: str
    start: float
    columns: str
    what: str


LOGS = (
    OpenLoopLog("pp", "finn_aero_ol_pitch_pulse.csv.gz", "yaw", 0.0,
                "time=time,Vp=pitch_voltage,theta=pitch_angle", "pitch pulse (-20 V main)"),
    OpenLoopLog("yp", "finn_aero_ol_yaw_pulse.csv.gz", "none", 0.0,
                "time=time,Vy=yaw_voltage,psi=yaw_angle", "yaw pulse (+20 V tail)"),
    OpenLoopLog("zf", "finn_aero_ol_zerov_free.csv.gz", "none", 5.8,
                "time=time,theta=pitch_angle,psi=yaw_angle", "free swing (0 V, both free)"),
    OpenLoopLog("zl", "finn_aero_ol_zerov_pitchlocked.csv.gz", "pitch", 5.6,
                "time=time,psi=yaw_angle", "spin-down (0 V, pitch locked)"),
)
CL_FILE = "finn_aero_cl_nominal_pd.csv.gz"
CL_COLUMNS = ("time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle,"
              "pitch_ref=pitch_ref,yaw_ref=yaw_ref")
#: the closed-loop PD log read as an open-loop one (the applied voltages as the inputs): the
#: judged kind's columns (both axes free, both rotors driven); row ``cl-ol`` of the table
CL_OPEN_LOOP = OpenLoopLog("cl", CL_FILE, "none", 0.0,
                           "time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,"
                           "psi=yaw_angle", "closed-loop PD, replayed open loop")
BY_KEY = {lg.key: lg for lg in (*LOGS, CL_OPEN_LOOP)}
#: ``main-LOG``: the main rotor's constants alone, fitted on the pitch pulse and LOG
MAIN_ROTOR = ("thrust_pitch", "drag_pitch", "thrust_reverse_pitch")


def default_data() -> Path:
    """``../shared/data/aero`` beside the project, or beside the worktrees' folder."""
    for p in (ROOT.parent / "shared" / "data" / "aero",
              ROOT.parent.parent / "shared" / "data" / "aero"):
        if p.is_dir():
            return p
    return ROOT.parent / "shared" / "data" / "aero"


def log_args(logs: list[OpenLoopLog], data: Path) -> list[str]:
    """calibrate's positional logs and their --lock, --start, --columns."""
    args = [str(data / lg.file) for lg in logs]
    args += ["--lock", ",".join(lg.lock for lg in logs),
             "--start", ",".join(f"{lg.start:g}" for lg in logs)]
    for lg in logs:
        args += ["--columns", lg.columns]
    return args


@dataclass(frozen=True)
class Cost:
    """What one command cost: wall and process CPU time (s, the child's user + system) and
    the machine's 1-minute load average before and after it."""

    wall_s: float
    cpu_s: float
    load: tuple[float, float]

    def cells(self) -> dict[tuple[str, str], str]:
        return {("wall", "s"): f"{self.wall_s:.0f}", ("cpu", "s"): f"{self.cpu_s:.0f}",
                ("load", "1 min"): f"{self.load[0]:.1f}-{self.load[1]:.1f}"}


def run(cmd: list[str], *, env: dict[str, str] | None = None) -> Cost:
    """Run one command under ``nice -n 10``, echo it; return its :class:`Cost`."""
    print("$ " + shlex.join(cmd), flush=True)
    load0 = os.getloadavg()[0]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    res = subprocess.run(["nice", "-n", "10", *cmd], env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode not in (0, 1):
        sys.stderr.write(res.stdout[-2000:] + res.stderr[-4000:])
        raise SystemExit(f"failed ({res.returncode}): {shlex.join(cmd)}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return Cost(wall, cpu, (load0, os.getloadavg()[0]))


def score_open_loop(params: Path, data: Path, work: Path) -> dict[tuple[str, str], float]:
    """``calibrate --score-only`` of ``params`` on the four open-loop logs and on the
    closed-loop log replayed open loop (row ``cl-ol``: the applied voltages as inputs, the
    free re-simulation of the whole 30 s; yaw, held by feedback on the rig, drifts there
    by every steady torque error)."""
    out = work / f"score-{_tag(params)}.json"
    scored = (*LOGS, CL_OPEN_LOOP)
    run(["heli2dof", "calibrate", *log_args(list(scored), data), "--params", str(params),
         "--score-only", "--quiet", "--summary", str(out)])
    got = {}
    for lg, entry in zip(scored, json.loads(out.read_text())["logs"], strict=True):
        for axis in ("pitch", "yaw"):
            if entry.get(axis) is not None:
                got[("cl-ol" if lg is CL_OPEN_LOOP else lg.key, axis)] = float(entry[axis])
    return got


def score_closed_loop(params: Path, data: Path, work: Path) -> dict[tuple[str, str], float]:
    """``heli2dof validate`` of ``params`` on the closed-loop PD log (docs/validation.md)."""
    out = work / f"cl-{_tag(params)}.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT / "docs" / "examples"), env.get("PYTHONPATH", "")) if p)
    run(["heli2dof", "validate", str(data / CL_FILE), "--params", str(params), "--controller",
         "aero_pd_plugin:AeroPD", "--no-backlash", "--columns", CL_COLUMNS,
         "--summary", str(out)], env=env)
    axes = json.loads(out.read_text())["axes"]
    return {("cl", ax): float(axes[ax]["angle_fit_pct"]) for ax in ("pitch", "yaw")}


def _tag(path: Path) -> str:
    if not path.is_file():        # a preset's name
        return path.name
    return hashlib.sha1(path.read_bytes()).hexdigest()[:10]


def fit_logs(variant: str) -> tuple[list[OpenLoopLog], list[str]]:
    """The logs a variant fits and its extra calibrate arguments (without --holdout)."""
    kind, key = variant.split("-", 1)
    if kind == "loo":
        return [lg for lg in LOGS if lg.key != key], []
    if kind == "main":
        return [BY_KEY["pp"], BY_KEY[key]], ["--fit", ",".join(MAIN_ROTOR)]
    return [BY_KEY[key]], []


def fit(variant: str, params: Path, data: Path, work: Path, *, holdout: float,
        refit: bool) -> tuple[Path, dict, Cost | None]:
    """Run the variant's calibrate (or reuse its cached result and the cost it recorded)."""
    kind = variant.split("-", 1)[0]
    out = work / f"{variant}-{_tag(params)}.toml"
    summary = out.with_suffix(".json")
    costs = out.with_suffix(".cost.json")
    logs, extra = fit_logs(variant)
    if kind == "split":
        extra = [*extra, "--holdout", f"{holdout:g}"]
    cost = None
    if refit or not (out.exists() and summary.exists()):
        cost = run(["heli2dof", "calibrate", *log_args(logs, data), "--params", str(params),
                    *extra, "--quiet", "--out", str(out), "--summary", str(summary)])
        costs.write_text(json.dumps({"wall_s": cost.wall_s, "cpu_s": cost.cpu_s,
                                     "load": list(cost.load)}))
    else:
        print(f"# reused {out} ({variant})", flush=True)
        if costs.exists():
            c = json.loads(costs.read_text())
            cost = Cost(c["wall_s"], c["cpu_s"], tuple(c["load"]))
    return out, json.loads(summary.read_text()), cost


def variant_column(variant: str, params: Path, data: Path, work: Path, *, holdout: float,
                   refit: bool) -> dict[tuple[str, str], float | str]:
    """One fitted variant's column: every log scored, what its fit did not see in italics."""
    kind, key = variant.split("-", 1)
    fitted, summary, cost = fit(variant, params, data, work, holdout=holdout, refit=refit)
    seen = {lg.key for lg in fit_logs(variant)[0]}

    def mark(row: str, v: float) -> float | str:
        return v if row.split("-")[0] in seen else f"*{v:.1f}*"

    col: dict[tuple[str, str], float | str] = {}
    col.update({k: mark(k[0], v) for k, v in score_open_loop(fitted, data, work).items()})
    col.update({k: mark(k[0], v) for k, v in score_closed_loop(fitted, data, work).items()})
    if kind == "split":
        for ax, v in (summary.get("fit_percent") or {}).items():
            col[(key + "-first", ax)] = v
        tail = summary.get("holdout") or {}
        for ax, v in (tail.get("fit_percent") or {}).items():
            col[(key + "-tail", ax)] = f"*{v:.1f}*" if v is not None else "-"
        # (a tail that holds still, as the closed loop's, has almost no variance: its fit %
        # says little, its RMS error in mrad what the drift is)
        for ax, v in (tail.get("rms_error_rad") or {}).items():
            col[(key + "-tail", ax + " RMS mrad")] = f"*{1e3 * v:.1f}*"
    if cost is not None:
        col.update(cost.cells())
    return col


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["judged"]:      # the judged kind, synthetic (tools/heldout_judged.py)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import heldout_judged

        return heldout_judged.main(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=PUBLISHED,
                    help="the file to judge, and the start of every fit")
    ap.add_argument("--variants", default="none,split-zf,split-pp")
    ap.add_argument("--holdout", type=float, default=0.5, help="split-*: tail kept out")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "heldout")
    ap.add_argument("--refit", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the table as JSON")
    a = ap.parse_args(argv)
    data = a.data or default_data()
    if not (data / CL_FILE).exists():
        print(f"no unit F logs in {data}", file=sys.stderr)
        return 2
    a.work.mkdir(parents=True, exist_ok=True)
    params = a.params.resolve() if a.params.is_file() else a.params
    columns: dict[str, dict[tuple[str, str], float | str]] = {}
    for variant in a.variants.split(","):
        if variant == "none":
            col: dict[tuple[str, str], float | str] = {}
            col.update(score_open_loop(params, data, a.work))
            col.update(score_closed_loop(params, data, a.work))
            columns[variant] = col
            continue
        kind, key = variant.split("-", 1)
        if kind not in ("loo", "split", "alone", "main") or key not in BY_KEY or (
                kind == "loo" and key == CL_OPEN_LOOP.key) or (kind == "main" and key == "pp"):
            ap.error(f"unknown variant {variant!r}")
        columns[variant] = variant_column(variant, params, data, a.work,
                                          holdout=a.holdout, refit=a.refit)
    _print_table(columns)
    if a.json:
        a.json.write_text(json.dumps({v: {f"{k[0]}/{k[1]}": x for k, x in c.items()}
                                      for v, c in columns.items()}, indent=1))
    return 0


def _print_table(columns: dict[str, dict]) -> None:
    rows: list[tuple[str, str]] = []
    for c in columns.values():
        rows += [k for k in c if k not in rows]
    order = {k: i for i, k in enumerate(["pp", "yp", "zf", "zl", "cl"])}
    rows.sort(key=lambda k: (k[0] in ("wall", "cpu", "load"),
                             order.get(k[0].split("-")[0], 9), k[0], k[1]))
    print("\n| log | axis | " + " | ".join(columns) + " |")
    print("|---|---|" + "---:|" * len(columns))
    for k in rows:
        cells = []
        for c in columns.values():
            v = c.get(k, "")
            cells.append(f"{v:.1f}" if isinstance(v, float) else str(v))
        print(f"| {k[0]} | {k[1]} | " + " | ".join(cells) + " |")
    print("(*italic*: held out of that variant's fit; cl: heli2dof validate, the lab's PD law "
          "closing the loop; cl-ol: the same log replayed open loop, calibrate --score-only)")


if __name__ == "__main__":
    raise SystemExit(main())
