"""What a sweep's table says: the aggregate (JSON and markdown), plots, and its worst runs.

The aggregate over the runs that did not fail: the breach rate (runs with at least one
constraint breach), p50 / p95 / max of the peak error per axis and of the RMS error, and of
the input total variation; how many runs stopped early and how many failed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from twin.text import counted

__all__ = ["aggregate", "aggregate_markdown", "parameter_columns", "plot_errors",
           "rank_correlation", "variance_share", "worst_runs", "AXES"]

AXES = ("pitch", "yaw")


def _column(table: Any, name: str) -> np.ndarray:
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    return np.array([np.nan if v is None else v for v in table.column(name).to_pylist()],
                    dtype=float)


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"p50": None, "p95": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p95": float(np.percentile(x, 95)),
            "max": float(np.max(x))}


def aggregate(table: Any, spec: dict[str, Any], *, wall_s: float | None = None
              ) -> dict[str, Any]:
    """The aggregate of a sweep's table (JSON-ready).

    Parameters
    ----------
    table
        The ``pyarrow.Table`` of the runs.
    spec
        The sweep's spec (stored with the aggregate).
    wall_s
        Wall time of the sweep, s (reported with the rig-runs/s it implies).
    """
    errors = table.column("error").to_pylist() if "error" in table.column_names \
        else [None] * table.num_rows
    failed = np.array([e is not None for e in errors])
    ok = ~failed
    breaches = _column(table, "constraint_breaches")[ok]
    stopped = np.array([bool(v) for v in table.column("stopped_early").to_pylist()])[ok] \
        if "stopped_early" in table.column_names else np.zeros(int(ok.sum()), bool)
    out: dict[str, Any] = {
        "spec": spec, "runs": int(table.num_rows), "failed": int(failed.sum()),
        "breach_rate": float(np.mean(breaches > 0)) if breaches.size else None,
        "stopped_early": int(stopped.sum()),
    }
    for metric in ("max_abs_error_rad", "rms_error_rad", "input_total_variation"):
        out[metric] = {ax: _quantiles(_column(table, f"{metric}_{ax}")[ok]) for ax in AXES}
    if wall_s is not None:
        out["wall_s"] = float(wall_s)
        out["rig_runs_per_s"] = table.num_rows / wall_s if wall_s > 0 else None
    return out


def _gains_line(gains: dict[str, Any]) -> str:
    """``key = value`` pairs of the gains a sweep ran with, numbers to 4 digits."""
    def fmt(v: Any) -> str:
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(e) for e in v) + "]"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    return "; ".join(f"{k} = {fmt(v)}" for k, v in gains.items()) or "the law's defaults"


def aggregate_markdown(agg: dict[str, Any]) -> str:
    """The aggregate as a markdown table (errors in degrees, TV in volts)."""
    spec = agg["spec"]
    deg = 180.0 / math.pi

    def fmt(v: float | None, scale: float = 1.0, digits: int = 3) -> str:
        return "–" if v is None else f"{v * scale:.{digits}f}"

    rate = agg["breach_rate"]
    lines = [f"# Sweep: `{spec['controller']}` on `{spec['params']}`", "",
             f"{counted(agg['runs'], 'run')}, ±{100 * spec['perturb']:g} % plant constants, "
             f"±{100 * spec['backlash_spread']:g} % backlash, ±{spec['initial_spread']:g} rad "
             f"initial angles, {spec['noise']:g} rad encoder noise, {spec['duration']:g} s "
             f"each, seed {spec['seed']}.", "",
             f"Gains: {_gains_line(spec.get('gains') or {})}.", "",
             f"- breach rate: {'–' if rate is None else f'{100 * rate:.1f} %'}"
             f" (runs with at least one step of |error| ≥ k_a)",
             f"- stopped early: {agg['stopped_early']}; failed: {agg['failed']}"]
    if agg.get("wall_s") is not None:
        lines.append(f"- wall time {agg['wall_s']:.1f} s, {agg['rig_runs_per_s']:.2f} rig-runs/s")
    checks = agg.get("worst_rerun_checks") or []
    if checks:
        ok = sum(bool(c["reproduced"]) for c in checks)
        lines.append(f"- worst runs re-run alone through `simulate`'s path: {ok} of "
                     f"{len(checks)} reproduce their rows")
    lines += ["", "| figure | axis | p50 | p95 | max |", "|---|---|---:|---:|---:|"]
    for metric, label, scale, digits in (
            ("max_abs_error_rad", r"peak \|error\| [deg]", deg, 3),
            ("rms_error_rad", "RMS error [deg]", deg, 3),
            ("input_total_variation", "input TV [V]", 1.0, 1)):
        for ax in AXES:
            q = agg[metric][ax]
            lines.append(f"| {label} | {ax} | {fmt(q['p50'], scale, digits)} | "
                         f"{fmt(q['p95'], scale, digits)} | {fmt(q['max'], scale, digits)} |")
    return "\n".join(lines) + "\n"


def parameter_columns(table: Any) -> list[str]:
    """The drawn parameters of a table that the sweep varied: the value of every spread
    field and the initial angles, leaving out those with one value in every run (a spread
    of zero)."""
    factors = [c[2:] for c in table.column_names if c.startswith("f_")]
    names = [c for c in factors if c in table.column_names] + [
        c for c in ("theta0", "psi0") if c in table.column_names]
    varied = []
    for name in names:
        x = _column(table, name)
        x = x[np.isfinite(x)]
        if x.size and np.ptp(x) > 1e-12 * max(1.0, float(np.max(np.abs(x)))):
            varied.append(name)
    return varied


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation of ``y`` with ``x`` over the finite pairs (None if fewer
    than 3 or either is constant): the sign and strength of a monotone effect."""
    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return None
    return float(spearmanr(x[ok], y[ok]).statistic)


#: Equal-count bins of a parameter for :func:`variance_share`.
SENSITIVITY_BINS = 10


def _bin_of(x: np.ndarray, bins: int) -> np.ndarray:
    edges = np.quantile(x, np.linspace(0.0, 1.0, bins + 1))
    return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)


def variance_share(x: np.ndarray, y: np.ndarray, bins: int = SENSITIVITY_BINS
                   ) -> float | None:
    """Share of the variance of ``y`` explained by ``x`` alone: the correlation ratio
    η² = Var(E[y | x]) / Var(y), with E[y | x] the mean of ``y`` in ``bins`` equal-count
    bins of ``x`` (the binned estimate of the first-order Sobol index).

    Unlike a correlation it sees two-sided effects (an error that grows with |Δx| either
    way). With independent draws it is about ``(bins - 1) / (N - 1)`` by chance alone.
    None if fewer than ``2 * bins`` finite pairs or either is constant.
    """
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 2 * bins or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    idx = _bin_of(x, bins)
    counts = np.bincount(idx, minlength=bins)
    means = np.bincount(idx, weights=y, minlength=bins) / np.maximum(counts, 1)
    between = float(np.sum(counts * (means - y.mean()) ** 2))
    return between / float(np.sum((y - y.mean()) ** 2))


def _units() -> dict[str, str]:
    from dataclasses import fields

    from twin.plant.params import HeliParams

    return {f.name: f.metadata.get("unit", "") for f in fields(HeliParams)}


def _abscissa(table: Any, name: str, units: dict[str, str]) -> tuple[np.ndarray, str, str]:
    """What to draw a parameter as: (x, axis label, title note). A plant constant is drawn
    as its deviation from nominal in %, an initial angle in degrees."""
    if name in ("theta0", "psi0"):
        return _column(table, name) * 180.0 / math.pi, f"{name} [deg]", "initial angle"
    x = 100.0 * (_column(table, f"f_{name}") - 1.0)
    value = _column(table, name)
    factor = _column(table, f"f_{name}")
    ok = np.isfinite(value) & np.isfinite(factor) & (factor != 0)
    nominal = float(np.median(value[ok] / factor[ok])) if ok.any() else float("nan")
    unit = units.get(name, "")
    unit = "" if unit in ("", "1") else f" {unit}"
    return x, f"{name}: deviation from nominal [%]", f"nominal {nominal:.4g}{unit}"


def plot_errors(table: Any, folder: Path) -> list[Path]:
    """PNG plots of the peak error against every varied parameter (needs matplotlib, the
    ``figures`` extra).

    ``sensitivity.png`` first: per axis, the share of the peak error's variance that each
    parameter explains alone (:func:`variance_share`), which names the parameters that
    drive the error. Then ``error_vs_<parameter>.png``: peak |error| of each axis against
    the parameter's deviation from nominal, with its bin means, rank correlation ρ and η²
    (breaching runs in red; the bound k_a dashed when the errors come within half of it,
    else named in the panel's title so the points keep their scale).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    deg = 180.0 / math.pi
    names = parameter_columns(table)
    errors = {axis: _column(table, f"max_abs_error_rad_{axis}") * deg for axis in AXES}
    drawn = {n: _abscissa(table, n, _units()) for n in names}
    xs = {n: d[0] for n, d in drawn.items()}
    rho = {axis: [rank_correlation(xs[n], errors[axis]) for n in names] for axis in AXES}
    share = {axis: [variance_share(xs[n], errors[axis]) for n in names] for axis in AXES}
    paths = []
    if names:
        fig = _sensitivity_figure(plt, names, share, table.num_rows)
        paths.append(_save(plt, fig, folder / "sensitivity.png"))
    breach = _column(table, "constraint_breaches") > 0
    bounds = {axis: _column(table, f"k_a_{axis}") * deg for axis in AXES}
    for j, name in enumerate(names):
        x, xlabel, note = drawn[name]
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharex=True, constrained_layout=True)
        for ax, axis in zip(axes, AXES, strict=True):
            _error_panel(ax, x, errors[axis], breach, bounds[axis],
                         (rho[axis][j], share[axis][j]))
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"peak |{axis} error| [deg]")
        axes[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"peak tracking error against {name} ({note})")
        paths.append(_save(plt, fig, folder / f"error_vs_{name}.png"))
    return paths


def _save(plt: Any, fig: Any, path: Path) -> Path:
    """Write ``fig`` to ``path`` and close it."""
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _sensitivity_figure(plt: Any, names: list[str], share: dict[str, list[float | None]],
                        runs: int) -> Any:
    """The bars of each parameter's share of the peak error's variance, per axis, against
    the chance level of :data:`SENSITIVITY_BINS` bins over ``runs`` runs."""
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(names) + 2.0), 3.8),
                           constrained_layout=True)
    pos = np.arange(len(names))
    for k, (axis, colour) in enumerate(zip(AXES, ("tab:blue", "tab:orange"), strict=True)):
        vals = [0.0 if v is None else v for v in share[axis]]
        ax.bar(pos + (k - 0.5) * 0.38, vals, width=0.38, color=colour,
               label=f"peak |{axis} error| (sum {sum(vals):.2f}; the rest: "
               "interactions, noise)")
    chance = (SENSITIVITY_BINS - 1) / max(runs - 1, 1)
    ax.axhline(chance, color="0.3", ls=":", lw=1, label="chance level")
    ax.set_xticks(pos, names)
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("share of variance, η²")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"what drives the peak error: variance explained by each parameter "
                 f"alone ({counted(runs, 'run')}, {SENSITIVITY_BINS} bins)", fontsize=10)
    return fig


def _error_panel(ax: Any, x: np.ndarray, y: np.ndarray, breach: np.ndarray,
                 bound_deg: np.ndarray, figures: tuple[float | None, float | None]) -> None:
    """One axis's panel: peak |error| ``y`` (deg) of every run against ``x`` (breaches in
    red), the bin means, ρ and η² (``figures``) in the title, and the bound k_a (deg)
    dashed, or named in the title where the errors stay under half of it."""
    ax.scatter(x[~breach], y[~breach], s=8, alpha=0.6, color="tab:blue", label="no breach")
    if breach.any():
        ax.scatter(x[breach], y[breach], s=10, alpha=0.8, color="tab:red", label="breach")
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() >= 2 * SENSITIVITY_BINS:
        idx = _bin_of(x[ok], SENSITIVITY_BINS)
        centres = [np.median(x[ok][idx == b]) for b in range(SENSITIVITY_BINS)]
        means = [np.mean(y[ok][idx == b]) for b in range(SENSITIVITY_BINS)]
        ax.plot(centres, means, color="k", lw=1.5, marker="o", ms=3, label="bin mean")
    r, e = figures
    title = ["ρ = –" if r is None else f"ρ = {r:+.2f}",
             "η² = –" if e is None else f"η² = {e:.2f}"]
    if np.isfinite(bound_deg).any():
        bound = float(np.nanmax(bound_deg))
        if np.nanmax(y, initial=0.0) >= 0.5 * bound:
            ax.axhline(bound, color="0.3", ls="--", lw=1, label="k_a")
        else:
            title.append(f"k_a = {bound:.3g}° (off scale)")
    ax.set_title(", ".join(title), fontsize=9)
    ax.grid(alpha=0.3)


def worst_runs(table: Any, k: int) -> list[int]:
    """Indices of the ``k`` worst runs that did not fail: breaches first, then the largest
    peak error relative to k_a (either axis)."""
    if k <= 0:
        return []
    errors = table.column("error").to_pylist() if "error" in table.column_names \
        else [None] * table.num_rows
    idx = np.array(table.column("index").to_pylist())
    rel = np.fmax(_column(table, "max_error_over_ka_pitch"),
                  _column(table, "max_error_over_ka_yaw"))
    breaches = _column(table, "constraint_breaches")
    keys = [(-int(b > 0), -float(r), int(i))
            for b, r, i, e in zip(breaches, rel, idx, errors, strict=True)
            if e is None and np.isfinite(r)]
    return [i for _, _, i in sorted(keys)[:k]]


def write_aggregate(agg: dict[str, Any], folder: Path) -> tuple[Path, Path]:
    """Write ``summary.json`` and ``summary.md``; return their paths."""
    js, md = folder / "summary.json", folder / "summary.md"
    js.write_text(json.dumps(agg, indent=2) + "\n")
    md.write_text(aggregate_markdown(agg))
    return js, md
