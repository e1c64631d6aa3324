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

__all__ = ["aggregate", "aggregate_markdown", "plot_errors", "worst_runs", "AXES"]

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


def aggregate_markdown(agg: dict[str, Any]) -> str:
    """The aggregate as a markdown table (errors in degrees, TV in volts)."""
    spec = agg["spec"]
    deg = 180.0 / math.pi

    def fmt(v: float | None, scale: float = 1.0, digits: int = 3) -> str:
        return "–" if v is None else f"{v * scale:.{digits}f}"

    rate = agg["breach_rate"]
    lines = [f"# Sweep: `{spec['controller']}` on `{spec['params']}`", "",
             f"{agg['runs']} runs, ±{100 * spec['perturb']:g} % plant constants, "
             f"±{100 * spec['backlash_spread']:g} % backlash, ±{spec['initial_spread']:g} rad "
             f"initial angles, {spec['noise']:g} rad encoder noise, {spec['duration']:g} s "
             f"each, seed {spec['seed']}.", "",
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
    """The drawn parameters of a table: the values of every spread field and the initial
    angles."""
    factors = [c[2:] for c in table.column_names if c.startswith("f_")]
    return [c for c in factors if c in table.column_names] + [
        c for c in ("theta0", "psi0") if c in table.column_names]


def plot_errors(table: Any, folder: Path) -> list[Path]:
    """One PNG per drawn parameter: peak |error| of each axis against it (breaching runs in
    red, the bound k_a dashed). Needs matplotlib (the ``figures`` extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    deg = 180.0 / math.pi
    breach = _column(table, "constraint_breaches") > 0
    paths = []
    for name in parameter_columns(table):
        x = _column(table, name)
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharex=True, constrained_layout=True)
        for ax, axis in zip(axes, AXES, strict=True):
            y = _column(table, f"max_abs_error_rad_{axis}") * deg
            ax.scatter(x[~breach], y[~breach], s=8, alpha=0.6, color="tab:blue",
                       label="no breach")
            if breach.any():
                ax.scatter(x[breach], y[breach], s=10, alpha=0.8, color="tab:red",
                           label="breach")
            ka = _column(table, f"k_a_{axis}")
            if np.isfinite(ka).any():
                ax.axhline(np.nanmax(ka) * deg, color="0.3", ls="--", lw=1, label="k_a")
            ax.set_xlabel(name)
            ax.set_ylabel(f"peak |{axis} error| [deg]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"peak tracking error against {name}")
        path = folder / f"error_vs_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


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
