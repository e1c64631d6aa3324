"""Tune ANNIBOCC's gains for the ``quanser-heli`` rig (+-24 V pitch / +-15 V yaw) on the twin.

With the paper's gains (c1 = diag(100, 100), c2 = diag(150, 100), lambda = 0.1) ANNIBOCC keeps
the output constraint on ``quanser-heli`` but its command is far beyond the amplifier: tau
bangs between the voltage limits (input total variation ~1.4e4 V per axis per 10 s). This
script searches c1, c2 (per axis) and lambda for a set that a lab would put on the rig.

Search (deterministic: the twin has no noise source, and the search has no random draws)
-----------------------------------------------------------------------------------------
1. Coarse grid over log-spaced *common* gains c1 = (a, a), c2 = (b, b) and lambda.
2. Coordinate descent in log space over the five gains (c1_p, c1_y, c2_p, c2_y, lambda),
   starting from the best grid point: try each gain x/÷ a step factor, keep any improvement,
   halve the log step when a sweep finds none, stop at a minimum step or an evaluation budget.

Each candidate runs the closed loop on the twin (``SimRig(plant)``, the paper's reference
``make_reference("paper")``, controller on the preset's nominal model), ``--duration`` seconds,
on the nominal plant and on the +-20 % perturbed plants
``PRESETS[preset].perturbed(default_rng(seed), 0.2)`` of ``--train-seeds`` (default 100-102;
without them the search sits on the error bound and the set degrades to ~3 deg on a perturbed
plant). The hard constraints must hold on every one of these plants; the cost is their mean.
``--robustness`` then checks the winner for 25 s and on seeds 0-4, which the search never saw.

Objective
---------
Hard (infeasible candidates get a penalty of 1e6 plus the size of the violation, so the
descent can still climb towards feasibility):

- the run completes (not stopped early) with 0 constraint breaches (|z1| < k_a);
- max |error| <= ``--max-error-deg`` (default 1.5 deg) on both axes.

Minimised: ``sum_i TV_i + 1000 * sum_i sat_i``, where ``TV_i = sum_k |tau_i(k+1) - tau_i(k)|``
(V) is the applied input's total variation and ``sat_i`` the fraction of steps with
``|tau_i| >= 0.999 * v_max_i`` (1000 V per unit fraction: 10 % of the time saturated costs as
much as 100 V of TV).

``k_a`` is *not* tuned: it is the output-constraint specification the run is judged against
(:func:`twin.run.scenario.scenario_k_a`, default 0.1 rad), not a performance knob; tightening it
would change what "no breach" means. ``gamma`` and ``sigma`` stay at the paper's values: with
the printed (raw) RBF input, u_d of order 10 V puts zeta far from the +-1 centres and the
network is nearly inert, so they hardly change the loop.

Usage::

    python tools/tune_annibocc.py                   # full search, ~80 s, prints the table
    python tools/tune_annibocc.py --write           # also print a dict to paste
    python tools/tune_annibocc.py --robustness      # plus 25 s and +-20 % plant checks
    python tools/tune_annibocc.py --quick           # tiny grid, 2 s, nominal only (smoke)
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # allow ``python tools/tune_annibocc.py`` from a checkout
    sys.path.insert(0, str(ROOT))

from controllers import make_controller, make_reference  # noqa: E402
from twin.hal.sim import SimRig  # noqa: E402
from twin.plant.params import PRESETS, HeliParams  # noqa: E402
from twin.run.loop import run_closed_loop, summarize  # noqa: E402
from twin.run.scenario import scenario_k_a  # noqa: E402

DEG = 180.0 / math.pi
#: The paper's section 4.1 gains (the ANNIBOCCGains defaults), for the comparison row.
PAPER_GAINS: dict[str, Any] = {"c1": (100.0, 100.0), "c2": (150.0, 100.0), "lam": 0.1}
SAT_WEIGHT_V = 1000.0
INFEASIBLE = 1e6
UNCERTAINTY = 0.2
#: Seeds of the +-20 % perturbed plants the search must also satisfy (disjoint from the
#: robustness check's seeds 0-4, so that check is on plants the search never saw).
TRAIN_SEEDS = (100, 101, 102)
#: Search coordinates, in order: (gain keyword, axis index or None for a scalar).
COORDS: tuple[tuple[str, int | None], ...] = (
    ("c1", 0), ("c1", 1), ("c2", 0), ("c2", 1), ("lam", None))


@dataclass
class Evaluation:
    """Figures of one closed-loop run."""

    gains: dict[str, Any]
    max_err_deg: np.ndarray
    rms_err_deg: np.ndarray
    tv: np.ndarray
    sat: np.ndarray
    breaches: int
    stopped_early: bool
    stop_reason: str
    max_abs_u_d: np.ndarray
    cost: float
    feasible: bool
    worst_err_deg: np.ndarray | None = None


def evaluate(gains: dict[str, Any], *, preset: str = "quanser-heli", duration: float = 10.0,
             max_error_deg: float = 1.5, controller: str = "annibocc",
             plant: HeliParams | None = None) -> Evaluation:
    """Run ``controller`` with ``gains`` on ``plant`` (default the preset) and score it.

    The controller always uses the preset's nominal model.
    """
    nominal = PRESETS[preset]
    plant = nominal if plant is None else plant
    ctrl = make_controller(controller, nominal.model(), nominal.control_period, **gains)
    result = run_closed_loop(ctrl, SimRig(plant), make_reference("paper"), duration)
    s = summarize(result, scenario_k_a(ctrl))
    tau = result.log.view("tau")[:result.log.n]
    tau = tau[np.all(np.isfinite(tau), axis=1)]
    vmax = plant.voltage_limits
    sat = (np.mean(np.abs(tau) >= 0.999 * vmax, axis=0) if len(tau) else np.zeros(2))
    max_err = np.asarray(s["max_abs_error_rad"]) * DEG
    tv = np.asarray(s["input_total_variation"])
    breaches, stopped = int(s["constraint_breaches"]), bool(s["stopped_early"])
    excess = float(np.sum(np.maximum(max_err - max_error_deg, 0.0)))
    feasible = not stopped and breaches == 0 and excess == 0.0
    cost = float(np.sum(tv) + SAT_WEIGHT_V * np.sum(sat))
    if not feasible:
        cost += INFEASIBLE * (1.0 + excess + (10.0 if stopped or breaches else 0.0))
    return Evaluation(gains=dict(gains), max_err_deg=max_err,
                      rms_err_deg=np.asarray(s["rms_error_rad"]) * DEG, tv=tv, sat=sat,
                      breaches=breaches, stopped_early=stopped, stop_reason=s["stop_reason"],
                      max_abs_u_d=np.asarray(s["max_abs_u_d"]), cost=cost, feasible=feasible)


def _vec_to_gains(x: np.ndarray) -> dict[str, Any]:
    """Log-gain vector (c1_p, c1_y, c2_p, c2_y, lambda) -> rounded gain keywords."""
    v = [float(f"{math.exp(xi):.4g}") for xi in x]
    return {"c1": (v[0], v[1]), "c2": (v[2], v[3]), "lam": v[4]}


def _gains_to_vec(g: dict[str, Any]) -> np.ndarray:
    return np.log([g["c1"][0], g["c1"][1], g["c2"][0], g["c2"][1], g["lam"]])


class Search:
    """Memoised, deterministic grid + coordinate-descent search."""

    def __init__(self, *, preset: str, duration: float, max_error_deg: float,
                 train_seeds: Sequence[int] = (), verbose: bool = True) -> None:
        self.kw = {"preset": preset, "duration": duration, "max_error_deg": max_error_deg}
        nominal = PRESETS[preset]
        self.plants: list[HeliParams] = [nominal] + [
            nominal.perturbed(np.random.default_rng(seed), UNCERTAINTY) for seed in train_seeds]
        self.cache: dict[tuple[float, ...], Evaluation] = {}
        self.verbose = verbose

    def __call__(self, gains: dict[str, Any]) -> Evaluation:
        """The candidate's nominal evaluation, with ``cost``/``feasible`` over all plants."""
        key = (*gains["c1"], *gains["c2"], gains["lam"])
        if key not in self.cache:
            evs = [evaluate(gains, plant=plant, **self.kw) for plant in self.plants]
            ev = evs[0]
            ev.cost = float(np.mean([e.cost for e in evs]))
            ev.feasible = all(e.feasible for e in evs)
            ev.worst_err_deg = np.max([e.max_err_deg for e in evs], axis=0)
            self.cache[key] = ev
            if self.verbose:
                print(f"  [{len(self.cache):4d}] {_fmt_gains(gains):46s} "
                      f"err={ev.max_err_deg[0]:.2f}/{ev.max_err_deg[1]:.2f} "
                      f"(worst {ev.worst_err_deg[0]:.2f}/{ev.worst_err_deg[1]:.2f}) deg "
                      f"TV={ev.tv[0]:.0f}/{ev.tv[1]:.0f} V "
                      f"sat={100 * ev.sat[0]:.0f}/{100 * ev.sat[1]:.0f} % "
                      f"{'ok' if ev.feasible else 'infeasible'}", flush=True)
        return self.cache[key]

    def grid(self, c1s: Sequence[float], c2s: Sequence[float],
             lams: Sequence[float]) -> Evaluation:
        best: Evaluation | None = None
        for a, b, lam in itertools.product(c1s, c2s, lams):
            ev = self({"c1": (a, a), "c2": (b, b), "lam": lam})
            if best is None or ev.cost < best.cost:
                best = ev
        assert best is not None
        return best

    def descend(self, start: Evaluation, *, step: float = math.log(2.0),
                min_step: float = math.log(1.1), budget: int = 100) -> Evaluation:
        best = start
        x = _gains_to_vec(start.gains)
        n0 = len(self.cache)
        while step >= min_step and len(self.cache) - n0 < budget:
            improved = False
            for i in range(len(COORDS)):
                for sign in (+1.0, -1.0):
                    if len(self.cache) - n0 >= budget:
                        break
                    y = x.copy()
                    y[i] += sign * step
                    ev = self(_vec_to_gains(y))
                    if ev.cost < best.cost:
                        best, x, improved = ev, _gains_to_vec(ev.gains), True
                        break
            if not improved:
                step /= 2.0
        return best


def _fmt_gains(g: dict[str, Any]) -> str:
    c1, c2 = g.get("c1", PAPER_GAINS["c1"]), g.get("c2", PAPER_GAINS["c2"])
    return (f"c1=({c1[0]:g},{c1[1]:g}) c2=({c2[0]:g},{c2[1]:g}) "
            f"lam={g.get('lam', PAPER_GAINS['lam']):g}")


def table(rows: Sequence[tuple[str, Evaluation]]) -> str:
    """Markdown comparison table (pitch/yaw per cell)."""
    head = ("| gains | max abs err [deg] | RMS err [deg] | TV [V] | breaches | stopped "
            "| time saturated [%] | max abs u_d [V] |")
    lines = [head, "|" + "---|" * 8]
    for name, ev in rows:
        lines.append(
            f"| {name} | {ev.max_err_deg[0]:.3f} / {ev.max_err_deg[1]:.3f} "
            f"| {ev.rms_err_deg[0]:.3f} / {ev.rms_err_deg[1]:.3f} "
            f"| {ev.tv[0]:.0f} / {ev.tv[1]:.0f} | {ev.breaches} | {ev.stopped_early} "
            f"| {100 * ev.sat[0]:.1f} / {100 * ev.sat[1]:.1f} "
            f"| {ev.max_abs_u_d[0]:.1f} / {ev.max_abs_u_d[1]:.1f} |")
    return "\n".join(lines)


def robustness(gains: dict[str, Any], *, preset: str, max_error_deg: float,
               seeds: Sequence[int] = (0, 1, 2, 3, 4)) -> list[tuple[str, Evaluation]]:
    """The set on a 25 s run, and 10 s on ``preset.perturbed(default_rng(seed), 0.2)``."""
    rows = [("25 s nominal", evaluate(gains, preset=preset, duration=25.0,
                                      max_error_deg=max_error_deg))]
    for seed in seeds:
        plant = PRESETS[preset].perturbed(np.random.default_rng(seed), UNCERTAINTY)
        rows.append((f"10 s, +-20 % plant, seed {seed}",
                     evaluate(gains, preset=preset, duration=10.0,
                              max_error_deg=max_error_deg, plant=plant)))
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="quanser-heli")
    ap.add_argument("--duration", type=float, default=10.0, help="run length, s (default 10)")
    ap.add_argument("--max-error-deg", type=float, default=1.5,
                    help="hard bound on max |error| per axis, deg (default 1.5)")
    ap.add_argument("--budget", type=int, default=100,
                    help="candidates of the local refinement (default 100)")
    ap.add_argument("--train-seeds", type=int, nargs="*", default=list(TRAIN_SEEDS),
                    help="seeds of +-20 %% perturbed plants every candidate must also satisfy "
                         f"(default {' '.join(map(str, TRAIN_SEEDS))}; none = nominal only)")
    ap.add_argument("--quick", action="store_true",
                    help="tiny grid, 2 s runs, 6 refinement evaluations (smoke test)")
    ap.add_argument("--write", action="store_true", help="print the best set as a dict")
    ap.add_argument("--robustness", action="store_true",
                    help="also run the best set for 25 s and on +-20 %% perturbed plants")
    ap.add_argument("--quiet", action="store_true", help="no per-candidate lines")
    args = ap.parse_args(argv)

    duration = 2.0 if args.quick else args.duration
    t0 = time.perf_counter()
    train_seeds = () if args.quick else tuple(args.train_seeds)
    search = Search(preset=args.preset, duration=duration, max_error_deg=args.max_error_deg,
                    train_seeds=train_seeds, verbose=not args.quiet)
    if args.quick:
        c1s, c2s, lams, budget = (5.0, 20.0), (5.0, 20.0), (0.1,), 6
    else:
        c1s, c2s, lams = (2.5, 10.0, 40.0), (2.5, 5.0, 10.0, 20.0), (0.1, 0.3)
        budget = args.budget
    print(f"coarse grid ({len(c1s) * len(c2s) * len(lams)} candidates x "
          f"{len(search.plants)} plants, {duration:g} s runs on {args.preset}; "
          f"train seeds {list(train_seeds)})")
    best = search.grid(c1s, c2s, lams)
    print(f"coordinate descent from {_fmt_gains(best.gains)} (budget {budget})")
    best = search.descend(best, budget=budget)
    wall = time.perf_counter() - t0

    paper = evaluate(PAPER_GAINS, preset=args.preset, duration=duration,
                     max_error_deg=args.max_error_deg)
    lqr = evaluate({}, preset=args.preset, duration=duration,
                   max_error_deg=args.max_error_deg, controller="lqr")
    print(f"\n{len(search.cache)} evaluations in {wall:.0f} s; best: {_fmt_gains(best.gains)}"
          f" ({'feasible' if best.feasible else 'NO FEASIBLE SET FOUND'})")
    print(f"\n{args.preset}, paper reference, {duration:g} s, k_a = 0.1 rad, "
          f"max |error| bound {args.max_error_deg:g} deg\n")
    print(table([("ANNIBOCC, paper gains", paper),
                 (f"ANNIBOCC, tuned {_fmt_gains(best.gains)}", best),
                 ("LQR+I (lab baseline)", lqr)]))
    if paper.tv.min() > 0:
        print(f"\nTV reduction vs paper gains: {paper.tv[0] / best.tv[0]:.0f}x pitch, "
              f"{paper.tv[1] / best.tv[1]:.0f}x yaw")
    if args.robustness:
        print(f"\nrobustness of {_fmt_gains(best.gains)}\n")
        print(table(robustness(best.gains, preset=args.preset,
                               max_error_deg=args.max_error_deg)))
    if args.write:
        g = best.gains
        print("\n# paste into controllers/annibocc.py")
        print(f"{{'c1': ({g['c1'][0]!r}, {g['c1'][1]!r}), "
              f"'c2': ({g['c2'][0]!r}, {g['c2'][1]!r}), 'lam': {g['lam']!r}}}")
    return 0 if best.feasible else 1


if __name__ == "__main__":
    raise SystemExit(main())
