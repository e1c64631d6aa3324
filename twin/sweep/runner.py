"""A whole sweep: missing batches through a backend, the table, the aggregate, plots, worst runs.

:func:`run_sweep` is what ``heli2dof sweep`` runs. It resumes: batches whose parts are in the
output folder are not run again (see :mod:`twin.sweep.store`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.sweep.backends import run_batches
from twin.sweep.engine import rerun
from twin.sweep.report import aggregate, plot_errors, worst_runs, write_aggregate
from twin.sweep.sampling import SweepSpec
from twin.sweep.store import SweepStore

__all__ = ["SweepOutcome", "rerun_differences", "run_sweep"]

log = logging.getLogger(__name__)

#: Relative difference above which a worst run's re-run is reported as not matching its row
#: (the two paths agree to round-off: streaming vs whole-log sums).
RERUN_TOLERANCE = 1e-9


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` wrote and measured."""

    table: Path
    aggregate: dict[str, Any]
    summary_json: Path
    summary_md: Path
    plots: list[Path] = field(default_factory=list)
    recordings: list[Path] = field(default_factory=list)
    #: Per re-run worst run: its index and what differs from its table row (empty: reproduced).
    rerun_checks: list[dict[str, Any]] = field(default_factory=list)
    runs_run: int = 0
    wall_s: float = 0.0


def run_sweep(spec: SweepSpec, out: str | Path, *, backend: str = "local",
              address: str | None = None, num_cpus: int | None = None,
              record_worst: int = 0, plots: bool = True,
              on_batch: Callable[[int, int, int], None] | None = None,
              step_progress: Callable[[int, int], None] | None = None) -> SweepOutcome:
    """Run (or finish) the sweep ``spec`` into the folder ``out``.

    Parameters
    ----------
    spec
        The sweep.
    out
        Output folder (see :mod:`twin.sweep.store`).
    backend, address, num_cpus
        See :func:`twin.sweep.backends.run_batches`.
    record_worst
        Re-run this many of the worst runs through the single-rig path into
        ``out/worst/run-NNNNN.rrd``.
    plots
        Write ``out/plots/error_vs_<parameter>.png`` (needs matplotlib).
    on_batch
        ``(runs done, runs total, runs in this batch)`` after each batch is stored.
    step_progress
        ``(k, n_steps)`` inside each local batch.
    """
    store = SweepStore(out, spec)
    batches = spec.batches()
    done = store.done()
    todo = [(b, r) for b, r in enumerate(batches) if b not in done]
    n_done = sum(len(batches[b]) for b in done if b < len(batches))
    if done:
        log.info("resuming %s: %d of %d batches already done", out, len(done), len(batches))
    t0 = time.perf_counter()
    runs_run = 0
    for bid, rows in run_batches(spec, todo, backend=backend, address=address,
                                 num_cpus=num_cpus, step_progress=step_progress):
        store.write_part(bid, rows)
        runs_run += len(rows)
        n_done += len(rows)
        if on_batch is not None:
            on_batch(n_done, spec.n, len(rows))
    wall = time.perf_counter() - t0
    table_path = store.write_table()
    table = store.table()
    agg = aggregate(table, spec.to_dict())
    agg["this_session"] = {"runs": runs_run, "wall_s": wall, "backend": backend,
                           "rig_runs_per_s": runs_run / wall if runs_run and wall > 0 else None}
    root = Path(out)
    outcome = SweepOutcome(table=table_path, aggregate=agg, summary_json=root / "summary.json",
                           summary_md=root / "summary.md", runs_run=runs_run, wall_s=wall)
    if plots:
        outcome.plots = plot_errors(table, root / "plots")
    rows = {r["index"]: r for r in table.to_pylist()}
    for index in worst_runs(table, record_worst):
        path = root / "worst" / f"run-{index:05d}.rrd"
        _, summary = rerun(spec, index, rrd_path=path)
        differences = rerun_differences(rows[index], summary)
        for line in differences:
            log.warning("run %d: the single-rig re-run does not reproduce its row: %s",
                        index, line)
        outcome.rerun_checks.append({"index": index, "recording": str(path.relative_to(root)),
                                     "reproduced": not differences,
                                     "differences": differences})
        outcome.recordings.append(path)
    agg["worst_recordings"] = [str(p.relative_to(root)) for p in outcome.recordings]
    agg["worst_rerun_checks"] = outcome.rerun_checks
    write_aggregate(agg, root)
    return outcome


def rerun_differences(row: dict[str, Any], summary: dict[str, Any]) -> list[str]:
    """What a single-rig re-run's summary does not reproduce of its table row.

    Parameters
    ----------
    row
        The run's row of the table (the batch engine's figures).
    summary
        The ``simulate``-path summary of the same draw, re-run alone.

    Returns
    -------
    list of str
        One line per figure that differs by more than :data:`RERUN_TOLERANCE` (relative,
        at least absolute 1e-9 in rad or V) and for a different stop reason; empty when the
        re-run reproduces the row.
    """
    out = []
    for key in ("max_abs_error_rad", "rms_error_rad", "input_total_variation"):
        for j, ax in enumerate(("pitch", "yaw")):
            a, b = row.get(f"{key}_{ax}"), summary[key][j]
            if a is None or abs(a - b) > RERUN_TOLERANCE * max(1.0, abs(b)):
                out.append(f"{key}_{ax}: re-run {b!r}, table {a!r}")
    if row.get("stop_reason") != summary["stop_reason"]:
        out.append(f"stop_reason: re-run {summary['stop_reason']!r}, table "
                   f"{row.get('stop_reason')!r}")
    return out
