"""The judged kind, synthetic: does the README's fit-from-preset recipe reach 85 %?

Issue 19 is judged on a log the project does not hold: unit F, 2-DOF open loop, both axes
free, 10 V on the main rotor then 10 V on the tail rotor, 35 s at 500 Hz, and logs like it.
The judge runs the README's two commands on it:

- ``heli2dof calibrate LOG.csv --params docs/calibration/quanser-aero-unitF.toml --columns
  $C2 --score-only`` (the published file as it is), and
- ``heli2dof calibrate LOG.csv --params quanser-aero --columns $C2 --out f.toml`` (the log
  alone, fitted from the preset), then re-simulates the log on ``f.toml``.

This tool writes logs of that kind from *plausible* unit F files (``--cases``,
``HIDDEN:PROTOCOL`` pairs) and runs both commands on each, as subprocesses under
``nice -n 10``, one at a time, with the README's column map. They are **synthetic logs of
plausible files**: the fit path's robustness is what they test (does the preset start
converge on the judged kind, whatever the unit's constants within what our logs allow), not
the structure's fidelity to a real rig, which only a real log can show.

Hidden files (``HIDDEN``): ``published`` (docs/calibration/quanser-aero-unitF.toml),
``equaldrag`` (the earlier file, -equaldrag.toml: both fit our logs, and they predict a
judged log very differently), or either with ``~SEED``: that file with every parameter of
:data:`PERTURBATION` moved by a uniform draw within its stated uncertainty.

Protocols (:data:`PROTOCOLS`): ``issue`` (the issue's: 1 s at 0 V, 10 V main to 18 s, then
10 V tail to 35 s), ``v6`` and ``v14`` (the same at 6 and 14 V), ``tail-first`` (the tail's
10 V first), ``gaps`` (main 10 V 2-10 s, tail 10 V 16-26 s, 0 V between and after: both
spin-downs recorded).

The logs are written as the real ones are (docs: ``../shared/data/aero/PROVENANCE.md``):
the angles zeroed at the start, on the encoders' grid (2048 counts/rev pitch, 4096 yaw, from
the hidden file's ``[sensors]``), columns ``time, pitch_voltage, yaw_voltage, pitch_angle,
yaw_angle``. The noise before quantisation (``--noise-rad``, default 2e-4 rad) is what gives
the real logs' flicker: their encoder counts reverse at rest rarely (0-2 % of count
changes, the ``reversals`` column reports the synthetic log's).

Usage::

    python tools/heldout.py judged [--cases published:issue,equaldrag:issue,...]
        [--work DIR] [--refit] [--json OUT.json] [--noise-rad 2e-4]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from twin.plant.params import load_params
from twin.plant.twin import Twin

sys.path.insert(0, str(Path(__file__).resolve().parent))   # the tools beside this one
from aero_2dof_csv import write_angles_csv  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CALIBRATION = ROOT / "docs" / "calibration"
HIDDEN = {"published": CALIBRATION / "quanser-aero-unitF.toml",
          "equaldrag": CALIBRATION / "quanser-aero-unitF-equaldrag.toml"}


def readme_c2() -> str:
    """The README's column map of a 2-DOF log (its ``C2=`` line), as a judge copies it."""
    import re

    m = re.search(r"^C2=(\S+)", (ROOT / "README.md").read_text(), re.M)
    if m is None:
        raise ValueError("README.md has no C2= line")
    return m.group(1)


README_C2 = readme_c2()
PRESET = "quanser-aero"

#: Uncertainty of each perturbed parameter: relative (``"%"``) or absolute (rad). The kinds'
#: defaults of ``--reference`` (``twin/calibration/references.py``: mass 0.5 %, inertia,
#: motor and rotor bench 5 %, friction 10 %), except: ``h`` 5 % (the section 9 fits moved it
#: by up to 6 %), ``drag_pitch`` 25 % (assumed, not measured; the two files differ by 30 %),
#: ``beam_drag_pitch`` 25 %, ``beam_tilt`` 0.02 rad (the fits: 0.154-0.174). ``L`` stays 0:
#: the encoders are zeroed at the hanging rest. ``beam_izz`` moves with ``beam_iyy`` (one draw):
#: with ``beam_ixx`` = 1e-5 (a thin beam) the tensor's triangle inequality keeps them equal.
PERTURBATION: dict[str, tuple[float, str]] = {
    "m": (0.5, "%"), "h": (5.0, "%"),
    "Jp": (5.0, "%"), "Jy": (5.0, "%"), "beam_iyy": (5.0, "%"),
    "rotor_inertia_pitch": (5.0, "%"), "rotor_inertia_yaw": (5.0, "%"),
    "motor_gain_pitch": (5.0, "%"), "motor_gain_yaw": (5.0, "%"),
    "motor_emf_pitch": (5.0, "%"), "motor_emf_yaw": (5.0, "%"),
    "thrust_pitch": (5.0, "%"), "thrust_yaw": (5.0, "%"),
    "drag_pitch": (25.0, "%"), "drag_yaw": (5.0, "%"),
    "Dp": (10.0, "%"), "Dy": (10.0, "%"), "coulomb_pitch": (10.0, "%"),
    "coulomb_yaw": (10.0, "%"), "beam_drag_pitch": (25.0, "%"), "beam_tilt": (0.02, "rad"),
}


@dataclass(frozen=True)
class Pulse:
    """``volts`` on one rotor (``channel`` 0: main, Vp; 1: tail, Vy) from ``on`` to ``off`` (s)."""

    channel: int
    volts: float
    on: float
    off: float


@dataclass(frozen=True)
class Protocol:
    """One open-loop experiment of the judged kind: both axes free, from rest."""

    key: str
    duration: float
    pulses: tuple[Pulse, ...]
    what: str

    def voltages(self, t: np.ndarray) -> np.ndarray:
        """The (n, 2) voltages (V) at the sample times ``t`` (s)."""
        u = np.zeros((len(t), 2))
        for p in self.pulses:
            u[(t >= p.on) & (t < p.off), p.channel] += p.volts
        return u


def _two_step(key: str, volts: float, first: int, what: str) -> Protocol:
    pulses = (Pulse(first, volts, 1.0, 18.0), Pulse(1 - first, volts, 18.0, np.inf))
    return Protocol(key, 35.0, pulses, what)


PROTOCOLS = {p.key: p for p in (
    _two_step("issue", 10.0, 0, "issue 19's: 10 V main 1-18 s, then 10 V tail 18-35 s"),
    _two_step("v6", 6.0, 0, "6 V main 1-18 s, then 6 V tail"),
    _two_step("v14", 14.0, 0, "14 V main 1-18 s, then 14 V tail"),
    _two_step("tail-first", 10.0, 1, "10 V tail 1-18 s, then 10 V main"),
    Protocol("gaps", 35.0, (Pulse(0, 10.0, 2.0, 10.0), Pulse(1, 10.0, 16.0, 26.0)),
             "10 V main 2-10 s, 10 V tail 16-26 s, 0 V between and after"),
)}
DEFAULT_CASES = ("published:issue,equaldrag:issue,published~1:issue,equaldrag~2:issue,"
                 "published:v6,published:v14,published:tail-first,published:gaps,"
                 "equaldrag:tail-first")


def perturbed(base: Path, seed: int, out: Path) -> Path:
    """Write ``base`` with each :data:`PERTURBATION` parameter moved uniformly within its
    uncertainty (``numpy`` generator ``seed``) to ``out``; return ``out``."""
    p = load_params(base)
    rng = np.random.default_rng(seed)
    moved = {}
    for name, (u, unit) in PERTURBATION.items():
        x = float(rng.uniform(-1.0, 1.0))
        v = float(getattr(p, name))
        moved[name] = v * (1.0 + x * u / 100.0) if unit == "%" else v + x * u
    moved["beam_izz"] = p.beam_izz * moved["beam_iyy"] / p.beam_iyy
    replace(p, **moved).save(out)
    return out


def hidden_file(key: str, work: Path) -> Path:
    """The parameter file of a ``HIDDEN`` key (``published``, ``equaldrag``, ``NAME~SEED``)."""
    name, _, seed = key.partition("~")
    if name not in HIDDEN:
        raise ValueError(f"unknown hidden file {key!r} (one of {sorted(HIDDEN)}, with ~SEED)")
    if not seed:
        return HIDDEN[name]
    return perturbed(HIDDEN[name], int(seed), work / f"hidden-{name}-{seed}.toml")


def write_judged_log(params: Path, protocol: Protocol, out: Path, *, noise_rad: float = 2e-4,
                     seed: int = 0) -> dict[str, float]:
    """Write ``protocol`` run on the rig ``params`` (a :class:`Twin`, gear slack on) as a CSV
    log like the real ones; return its sample count, yaw reach (rad) and encoder flicker."""
    p = load_params(params)
    tw = Twin(p, backlash=True)
    tw.reset(theta=float(p.rest_pitch), psi=0.0, theta_dot=0.0, psi_dot=0.0)
    n = int(round(protocol.duration * p.control_rate_hz)) + 1
    t = np.arange(n) * p.control_period
    u = protocol.voltages(t)
    x = np.zeros((n, 2))
    x0 = np.array(tw.state[:2])
    for k in range(n - 1):
        tw.step(u[k])
        x[k + 1] = np.array(tw.state[:2]) - x0
    if noise_rad > 0:
        x += np.random.default_rng(seed).normal(0.0, noise_rad, x.shape)
    q = np.asarray(p.encoder_resolution, dtype=float)
    counts = np.round(x / q)
    x = counts * q
    write_angles_csv(out, t, u, x)
    return {"samples": n, "yaw_reach_rad": float(np.abs(x[:, 1]).max()),
            "pitch_reach_rad": float(np.abs(x[:, 0]).max()),
            "reversals": reversal_fraction(counts)}


def reversal_fraction(counts: np.ndarray) -> float:
    """The share of encoder count changes that reverse the previous one (flicker), over
    both axes: 0-2 % on unit F's real open-loop logs, 8-11 % on its closed-loop log."""
    steps = np.diff(counts, axis=0)
    rev = tot = 0
    for ax in range(counts.shape[1]):
        nz = steps[:, ax][steps[:, ax] != 0]
        rev += int(np.sum(nz[1:] * nz[:-1] < 0))
        tot += len(nz)
    return rev / max(tot, 1)


@dataclass(frozen=True)
class Ran:
    """One command's exit status, the tail of its error output, and what it cost: wall and
    process CPU time (s, the child's user + system), the 1-minute load before and after."""

    rc: int
    err: str
    wall_s: float
    cpu_s: float
    load: tuple[float, float]


def run(cmd: list[str], *, keep: Path | None = None) -> Ran:
    """Run one command under ``nice -n 10`` (echoed), one at a time; return :class:`Ran`.
    ``keep``: a file for the command's whole output (calibrate's report of what it held)."""
    import os
    import resource
    import shlex
    import time

    print("$ " + shlex.join(cmd), flush=True)
    load0 = os.getloadavg()[0]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    res = subprocess.run(["nice", "-n", "10", *cmd], capture_output=True, text=True)
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if keep is not None:
        keep.write_text(res.stdout + res.stderr)
    return Ran(res.returncode, res.stderr[-600:], wall, cpu, (load0, os.getloadavg()[0]))


def score(log: Path, params: str | Path, columns: str, out: Path) -> dict[str, float] | str:
    """``heli2dof calibrate LOG --params P --columns C --score-only``: fit % per axis, or the
    refusal's message."""
    ran = run(["heli2dof", "calibrate", str(log), "--params", str(params), "--columns",
               columns, "--score-only", "--quiet", "--summary", str(out)])
    if ran.rc not in (0, 1):
        return "refused: " + ran.err.strip().splitlines()[-1][:160]
    entry = json.loads(out.read_text())["logs"][0]
    return {ax: float(entry[ax]) for ax in ("pitch", "yaw")}


def fit_from_preset(log: Path, columns: str, out: Path, *, refit: bool,
                    extra: tuple[str, ...] = ()) -> dict:
    """The README's ``heli2dof calibrate LOG --params quanser-aero --columns C --out f.toml``
    (with ``--summary``; its report kept beside ``out``), cached in ``out``'s folder; return
    its record."""
    record = out.with_suffix(".run.json")
    if record.exists() and out.exists() and not refit:
        print(f"# reused {out}", flush=True)
        return json.loads(record.read_text())
    summary = out.with_suffix(".json")
    ran = run(["heli2dof", "calibrate", str(log), "--params", PRESET, "--columns", columns,
               *extra, "--out", str(out), "--summary", str(summary)],
              keep=out.with_suffix(".out"))
    rec: dict = {"rc": ran.rc, "wall_s": ran.wall_s, "cpu_s": ran.cpu_s, "load": ran.load}
    if ran.rc not in (0, 1):
        rec["refused"] = ran.err.strip().splitlines()[-1][:160]
    else:
        s = json.loads(summary.read_text())
        rec["fit_percent"] = s.get("fit_percent")
        rec["parameters"] = {k: v.get("value") for k, v in s.get("parameters", {}).items()}
    record.write_text(json.dumps(rec, indent=1))
    return rec


def judged_case(case: str, work: Path, *, refit: bool, noise_rad: float) -> dict:
    """One ``HIDDEN:PROTOCOL`` case: the log written, scored by the hidden file and both
    published candidates (``--score-only``), fitted from the preset with the README's
    columns, and the fitted file scored on the log (``--score-only``, the judge's figure)."""
    from twin.calibration.logs import DEGREES_YAW_RAD

    hidden_key, _, proto_key = case.partition(":")
    protocol = PROTOCOLS[proto_key]
    tag = case.replace(":", "-").replace("~", "")
    hidden = hidden_file(hidden_key, work)
    log = work / f"judged-{tag}.csv"
    row: dict = {"case": case, "what": protocol.what, "columns": README_C2}
    row["log"] = write_judged_log(hidden, protocol, log, noise_rad=noise_rad)
    # an undeclared yaw column (psi=yaw_angle, the README's map before :rad) is refused here
    row["log"]["undeclared_refused"] = row["log"]["yaw_reach_rad"] > DEGREES_YAW_RAD
    for name, params in (("hidden", hidden), *HIDDEN.items()):
        row[f"score:{name}"] = score(log, params, README_C2, work / f"score-{tag}-{name}.json")
    fitted = work / f"fit-{tag}.toml"
    rec = fit_from_preset(log, README_C2, fitted, refit=refit)
    if "refused" not in rec:
        rec["rescored"] = score(log, fitted, README_C2, work / f"score-{tag}-fit.json")
    row["fit"] = rec
    return row

def _pct(v: object, axis: str) -> str:
    return f"{v[axis]:.1f}" if isinstance(v, dict) and v.get(axis) is not None else "-"


def print_table(rows: list[dict]) -> None:
    """One markdown row per case: the log, the three --score-only figures, the fit."""
    print("\n| hidden file : protocol | yaw reach (rad) | flicker | hidden file, no fit | "
          "published, no fit | -equaldrag, no fit | **fit from preset** | fit's own | "
          "wall / CPU (s) | load |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        f = r["fit"]
        note = " (yaw > 5 turns)" if r["log"]["undeclared_refused"] else ""
        cells = [f"{r['log']['yaw_reach_rad']:.1f}", f"{100 * r['log']['reversals']:.1f} %"]
        for name in ("hidden", "published", "equaldrag"):
            v = r[f"score:{name}"]
            cells.append(f"{_pct(v, 'pitch')} / {_pct(v, 'yaw')}")
        cells.append(f"**{_pct(f.get('rescored'), 'pitch')} / {_pct(f.get('rescored'), 'yaw')}**"
                     + note)
        cells.append(f"{_pct(f.get('fit_percent'), 'pitch')} / {_pct(f.get('fit_percent'), 'yaw')}")
        cells.append(f"{f['wall_s']:.0f} / {f['cpu_s']:.0f}")
        cells.append(f"{f['load'][0]:.1f}-{f['load'][1]:.1f}")
        print(f"| {r['case']} | " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heldout.py judged", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=DEFAULT_CASES, help="HIDDEN:PROTOCOL, comma list")
    ap.add_argument("--work", type=Path,
                    default=Path(tempfile.gettempdir()) / "heldout-judged")
    ap.add_argument("--refit", action="store_true", help="fit again, not from the cache")
    ap.add_argument("--noise-rad", type=float, default=2e-4)
    ap.add_argument("--json", type=Path, default=None, help="write the rows as JSON")
    a = ap.parse_args(argv)
    a.work.mkdir(parents=True, exist_ok=True)
    cases = [c for c in a.cases.split(",") if c]
    for c in cases:
        h, _, pr = c.partition(":")
        if pr not in PROTOCOLS or h.partition("~")[0] not in HIDDEN:
            ap.error(f"unknown case {c!r}: HIDDEN ({sorted(HIDDEN)}, ~SEED) : PROTOCOL "
                     f"({sorted(PROTOCOLS)})")
    rows = []
    for c in cases:
        rows.append(judged_case(c, a.work, refit=a.refit, noise_rad=a.noise_rad))
        if a.json:
            a.json.write_text(json.dumps(rows, indent=1))
    print_table(rows)
    print("(synthetic logs of plausible unit F files: they test the fit path, not the "
          "structure's fidelity to a real rig)")
    return 0
