"""Constrained gain tuning over a parameter spread, with Optuna.

``heli2dof tune`` searches a controller's gains for the lowest **p95 peak tracking error**
(the 95th percentile over the sweep's runs of ``max |theta - theta_d|``, the larger of the two
axes, deg) over a Monte Carlo sweep (:mod:`twin.sweep.sampling`), subject to

- **zero breaches**: no run has a step with ``|error| >= k_a``, none stops early, none fails;
- **the voltage limits**: in no run is the command clamped by the safety layer's voltage
  limits on more than :data:`SATURATION_LIMIT` of the steps (per axis; the summary's
  ``saturated_fraction``). A short clamp during the start-up transient is allowed; a loop that
  lives on its limits is not.

Every trial runs the same sweep (the same seed: common random numbers, so trials differ only by
their gains) through the same backends as ``heli2dof sweep``. Optuna's TPE sampler proposes the
gains, in log space within the bounds of :data:`SEARCH_SPACES`; the constraints go to it as
trial constraints (``Trial.set_constraint``; values <= 0 are feasible). Every trial is
stored in Optuna's own storage (an SQLite file in the output folder), so an interrupted
study resumes where it stopped.
The first trial of a new study is the controller's current gains, the baseline the search must
beat. The best feasible trial is written as a gains file (top-level ``key = value`` TOML) that
``heli2dof simulate --gains FILE`` and ``heli2dof sweep --gains FILE`` read.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.sweep.backends import run_batches
from twin.sweep.report import aggregate
from twin.sweep.sampling import SweepSpec

__all__ = ["Dim", "SEARCH_SPACES", "plugin_search_space", "TrialFigures", "evaluate_gains",
           "tune", "gains_of",
           "write_gains_file", "TUNE_OBJECTIVE", "SATURATION_LIMIT"]

log = logging.getLogger(__name__)

DEG = 180.0 / math.pi
TUNE_OBJECTIVE = "p95 peak |error| [deg] (larger axis)"
#: Largest fraction of steps a run may spend with its command clamped at the voltage limits.
SATURATION_LIMIT = 0.01


@dataclass(frozen=True)
class Dim:
    """One searched number: gain ``gain`` (entry ``index`` of a per-axis or diagonal gain,
    ``None`` for a scalar), within ``[low, high]``, sampled in log space if ``log``."""

    gain: str
    index: int | None
    low: float
    high: float
    log: bool = True

    @property
    def name(self) -> str:
        """The Optuna parameter name, e.g. ``c1[0]``."""
        return self.gain if self.index is None else f"{self.gain}[{self.index}]"


def _axes(gain: str, low: float, high: float, n: int = 2) -> tuple[Dim, ...]:
    return tuple(Dim(gain, i, low, high) for i in range(n))


#: What ``tune`` searches per law (bounds about two decades around the defaults).
SEARCH_SPACES: dict[str, tuple[Dim, ...]] = {
    "annibocc": (*_axes("c1", 1.0, 300.0), *_axes("c2", 1.0, 300.0),
                 Dim("lam", None, 0.01, 10.0)),
    "smc": (*_axes("surface_gain", 0.5, 50.0), *_axes("switching_gain", 0.1, 50.0),
            Dim("boundary_layer", None, 1e-3, 1.0)),
    "lqr": (*_axes("Q", 1.0, 1e4, 6), *_axes("R", 0.01, 100.0)),
    "pid": _axes("bandwidth", 0.5, 30.0),
}


def plugin_search_space(controller: str) -> tuple[Dim, ...]:
    """What ``tune`` searches for a plugin law (:func:`controllers.plugins.tune_space`)."""
    from controllers.plugins import tune_space
    from controllers.registry import controller_entry

    dims: list[Dim] = []
    for key, (low, high, n) in tune_space(controller_entry(controller)).items():
        dims += _axes(key, low, high, n) if n > 1 else [Dim(key, None, low, high)]
    return tuple(dims)


def gains_of(values: dict[str, float], space: Sequence[Dim]) -> dict[str, Any]:
    """Controller keywords from Optuna parameter values (per-axis gains as lists)."""
    out: dict[str, Any] = {}
    for d in space:
        v = float(values[d.name])
        if d.index is None:
            out[d.gain] = v
        else:
            size = 1 + max(e.index for e in space if e.gain == d.gain)
            out.setdefault(d.gain, [0.0] * size)[d.index] = v
    return out


def values_of(gains: dict[str, Any], space: Sequence[Dim]) -> dict[str, float] | None:
    """Optuna parameter values of ``gains`` (inverse of :func:`gains_of`); ``None`` if a
    searched gain is missing or outside its bounds."""
    out = {}
    for d in space:
        if d.gain not in gains:
            return None
        v = np.asarray(gains[d.gain], dtype=float)
        if d.index is not None:
            v = np.diag(v) if v.ndim == 2 else np.atleast_1d(v)
            v = v[d.index] if v.size > 1 else v[0]
        v = float(v)
        if not d.low <= v <= d.high:
            return None
        out[d.name] = v
    return out


@dataclass
class TrialFigures:
    """What one candidate achieved over the sweep.

    Attributes
    ----------
    objective
        p95 over runs of the peak |error|, larger axis, deg.
    bad_runs
        Runs with a breach, an early stop or an error (must be 0).
    sat_excess
        ``max over runs and axes of saturated_fraction - SATURATION_LIMIT`` (must be <= 0).
    """

    objective: float
    bad_runs: int
    sat_excess: float

    @property
    def feasible(self) -> bool:
        """Zero bad runs and the command within the voltage limits."""
        return self.bad_runs == 0 and self.sat_excess <= 0.0

    def constraints(self) -> tuple[float, float]:
        """Optuna constraint values (<= 0 feasible)."""
        return float(self.bad_runs), float(self.sat_excess)


def evaluate_gains(spec: SweepSpec, gains: dict[str, Any], *, backend: str = "local",
                   address: str | None = None, num_cpus: int | None = None) -> TrialFigures:
    """Run the sweep ``spec`` with ``gains`` over its gains; the figures of the tuning goal."""
    trial = dataclasses.replace(spec, gains={**spec.gains, **gains})
    rows: list[dict[str, Any]] = []
    for _, batch_rows in run_batches(trial, list(enumerate(trial.batches())),
                                     backend=backend, address=address, num_cpus=num_cpus):
        rows += batch_rows
    import pyarrow as pa

    table = pa.Table.from_pylist(rows)
    agg = aggregate(table, trial.to_dict())
    peak = [agg["max_abs_error_rad"][ax]["p95"] for ax in ("pitch", "yaw")]
    objective = math.inf if None in peak else max(peak) * DEG
    bad = sum(1 for r in rows if r.get("error") is not None or r.get("stopped_early")
              or (r.get("constraint_breaches") or 0) > 0)
    sat = [r.get(f"saturated_fraction_{ax}") for r in rows for ax in ("pitch", "yaw")]
    excess = max(math.inf if v is None else v for v in sat) - SATURATION_LIMIT
    return TrialFigures(objective, bad, excess)


def tune(space: Sequence[Dim], evaluate: Callable[[dict[str, Any]], TrialFigures], *,
         n_trials: int, storage: str | None, study_name: str, seed: int = 0,
         baseline: dict[str, Any] | None = None,
         on_trial: Callable[[int, dict[str, Any], TrialFigures], None] | None = None) -> Any:
    """Minimise ``evaluate(gains).objective`` under its constraints with Optuna; return the
    ``optuna.Study`` (resumed from ``storage`` if it exists).

    Parameters
    ----------
    space
        The searched numbers.
    evaluate
        ``gains -> TrialFigures``.
    n_trials
        Trials to add in this call (a resumed study keeps its earlier trials).
    storage
        Optuna storage URL, e.g. ``sqlite:///OUT/study.db`` (``None``: in memory).
    study_name
        Name of the study in the storage.
    seed
        Seed of the sampler.
    baseline
        Gains to try first in a new study (if inside the bounds).
    on_trial
        ``(trial number, gains, figures)`` after each trial.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)   # before its "A new study" line
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize",
                                sampler=sampler, load_if_exists=True)
    if baseline is not None and not study.trials:
        values = values_of(baseline, space)
        if values is not None:
            study.enqueue_trial(values, user_attrs={"baseline": True})

    def objective(trial: optuna.Trial) -> float:
        values = {d.name: trial.suggest_float(d.name, d.low, d.high, log=d.log) for d in space}
        gains = gains_of(values, space)
        figures = evaluate(gains)
        for key, value in zip(("bad_runs", "sat_excess"), figures.constraints(), strict=True):
            trial.set_constraint(key, value)    # the sampler's constraints (<= 0 feasible)
        trial.set_user_attr("constraints", figures.constraints())
        trial.set_user_attr("bad_runs", figures.bad_runs)
        trial.set_user_attr("sat_excess", figures.sat_excess)
        trial.set_user_attr("gains", gains)
        if on_trial is not None:
            on_trial(trial.number, gains, figures)
        return figures.objective if math.isfinite(figures.objective) else 1e9

    study.optimize(objective, n_trials=n_trials)
    return study


def best_feasible(study: Any) -> Any | None:
    """The complete trial with the lowest objective among those meeting every constraint."""
    import optuna

    ok = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE
          and all(c <= 0 for c in t.user_attrs.get("constraints", (math.inf,)))]
    return min(ok, key=lambda t: t.value) if ok else None


def write_gains_file(path: Path, controller: str, gains: dict[str, Any],
                     header: Sequence[str] = ()) -> Path:
    """Write ``gains`` as a gains file: comment lines, then top-level ``key = value``."""
    import tomli_w

    from controllers.base import json_ready

    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# {controller} gains written by heli2dof tune", *(f"# {h}" for h in header)]
    path.write_text("\n".join(lines) + "\n" + tomli_w.dumps(json_ready(gains)))
    return path
