"""Several runs side by side: one comparison recording with one blueprint.

:func:`write_comparison` reads each recording (:func:`~twin.recording.replay.load_recording`)
and writes a new ``.rrd`` (a fresh recording id, the ``heli2dof`` application) that holds,
per run ``i``, its tracking, error and input in the display unit under ``/compare/<i>/...``
and the first run's reference and bounds under ``/compare/reference/<ax>``. Its blueprint
overlays the runs in each panel, every curve labelled by controller and parameters, beside
a results panel that lists the runs' summaries side by side. ``heli2dof replay A.rrd B.rrd
--compare`` writes it and opens it; the source files are left untouched.

=================================  ====================================  ==============
entity                             series                                unit
=================================  ====================================  ==============
``/compare/reference/<ax>``        ``y_d``, ``upper``, ``lower``          deg
``/compare/<i>/tracking/<ax>``     ``measured``                          deg
``/compare/<i>/error/<ax>``        ``z1``                                deg
``/compare/<i>/error_ka/<ax>``     ``z1_over_ka``                        1
``/compare/<i>/input/<ax>``        ``tau``                               V
``/compare/results``               markdown: the runs' summaries
=================================  ====================================  ==============
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controllers.registry import REGISTRY, ControllerEntry, recorded_law
from twin.recording.blueprint import legend_placement
from twin.recording.display import ANGLE_UNIT, DEG_PER_RAD, summary_rows
from twin.recording.recorder import RecordingError
from twin.recording.replay import Recording, load_recording, written_whole
from twin.recording.schema import APP_ID, AXES, STEP, TIME
from twin.run.loop import summarize

__all__ = ["run_label", "run_summary", "write_comparison", "comparison_blueprint",
           "COMPARE", "RUN_COLOURS"]

#: Root of the comparison entities.
COMPARE = "/compare"
_RESULTS = f"{COMPARE}/results"
#: Colours of further runs of a law already shown (colour-blind safe palette).
RUN_COLOURS = ((0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233),
               (230, 159, 0))
#: RGB of the matplotlib "tab:" colours the controller registry names (tab10 palette).
_TAB10 = {"tab:blue": (31, 119, 180), "tab:orange": (255, 127, 14), "tab:green": (44, 160, 44),
          "tab:red": (214, 39, 40), "tab:purple": (148, 103, 189), "tab:brown": (140, 86, 75),
          "tab:pink": (227, 119, 194), "tab:gray": (127, 127, 127),
          "tab:olive": (188, 189, 34), "tab:cyan": (23, 190, 207)}
_BOUND = (214, 39, 40)


def _builtin_entry(meta: dict[str, Any]) -> ControllerEntry | None:
    """The built-in registry entry of a recorded run's law, or ``None`` for a plugin law or
    an unknown name. A plugin law is never imported here: its path comes from the file, and
    comparing recordings from elsewhere must not run a module they name."""
    if meta.get("controller_plugin"):
        return None
    return REGISTRY.get(str(meta.get("controller")))


def run_label(rec: Recording) -> str:
    """``CONTROLLER · plant`` plus what sets the run apart (nominal model, network input)."""
    meta = rec.meta
    plant = (meta.get("plant") or {}).get("name", "?")
    nominal = (meta.get("nominal") or {}).get("name", plant)
    settings = meta.get("controller_settings") or {}
    entry = _builtin_entry(meta)
    label = entry.label if entry is not None else str(recorded_law(meta) or "?")
    parts = [f"{label} · {plant}"]
    if meta.get("gain_set") not in (None, "paper", "default"):
        parts.append(f"{meta['gain_set']} gains")
    if nominal != plant:
        parts.append(f"nominal {nominal}")
    if settings.get("rbf_input") not in (None, "raw"):
        parts.append(f"{settings['rbf_input']} NN input")
    if meta.get("backlash") is False:
        parts.append("no backlash")
    return ", ".join(parts)


def run_summary(rec: Recording) -> dict[str, Any]:
    """The run's summary (``twin.run.loop.summarize``): as stored at the finish, else
    computed by the same function from the recorded signals."""
    stored = (rec.outcome or {}).get("summary")
    if isinstance(stored, dict):
        return stored
    pairs = rec.pair  # (N, 2) [pitch, yaw]; NaN where the recording lacks the series
    n = rec.n
    state_true = np.concatenate([pairs("/tracking/{ax}:true"), pairs("/rate/{ax}:true")], 1)
    measured = np.concatenate([pairs("/tracking/{ax}:measured"), pairs("/rate/{ax}:measured")],
                              1)
    # summarize also reads the rig's sequence numbers (missed samples) and the flags
    seq = (rec.signal("/loop:seq") if "seq" in rec.layout.get("/loop", ())
           else np.arange(n, dtype=float))
    flags = {key: np.nan_to_num(rec.signal(f"/flags:{key}")) != 0
             for key in rec.layout.get("/flags", ())}
    log = SimpleNamespace(n=n, state_true=state_true, state_measured=measured,
                          y_d=pairs("/tracking/{ax}:y_d"), tau=pairs("/input/{ax}:tau"),
                          u_d=pairs("/input/{ax}:u_d"), u_sent=pairs("/input/{ax}:u_sent"),
                          seq=seq, flags=flags)
    outcome = rec.outcome or {}
    period = float(rec.meta.get("control_period_s") or outcome.get("period_s") or 0.0)
    result = SimpleNamespace(log=log, period=period, error=None, takeoff=None,
                             samples_missed=None,   # the sequence gaps above say it
                             takeoff_steps=int(outcome.get("takeoff_steps") or 0),
                             stopped_early=bool(outcome.get("stopped_early", False)),
                             stop_reason=str(outcome.get("stop_reason", "unknown")),
                             wall_s=float(outcome.get("wall_s", float("nan"))))
    k_a = np.asarray(rec.meta.get("k_a") or [np.inf, np.inf], dtype=float)
    return summarize(result, k_a)  # type: ignore[arg-type]


def _results_markdown(labels: Sequence[str], recs: Sequence[Recording],
                      summaries: Sequence[dict[str, Any]]) -> str:
    head = "| | " + " | ".join(f"**{i + 1}**: {lab}" for i, lab in enumerate(labels)) + " |"
    lines = ["## runs side by side (pitch / yaw)", "", head,
             "|---|" + "---:|" * len(labels)]
    per_run = [summary_rows(s) for s in summaries]
    for r, (label, *_rest) in enumerate(per_run[0]):
        cells = [f"{rows[r][1]} / {rows[r][2]}" for rows in per_run]
        lines.append(f"| {label.replace('|', chr(92) + '|')} | " + " | ".join(cells) + " |")
    lines.append("| constraint breaches | "
                 + " | ".join(str(s["constraint_breaches"]) for s in summaries) + " |")
    lines.append("| stop | " + " | ".join(
        "completed" if not s.get("stopped_early") else str(s.get("stop_reason"))
        for s in summaries) + " |")
    lines.append("| duration [s] | " + " | ".join(f"{s['duration_s']:.3f}" for s in summaries)
                 + " |")
    lines += ["", "### files", ""]
    lines += [f"{i + 1}. `{rec.path.name}`: {lab}; recording id `{rec.recording_id}`"
              for i, (rec, lab) in enumerate(zip(recs, labels, strict=True))]
    lines += ["", f"Angles in {ANGLE_UNIT}; the reference and ±k_a bounds drawn are run 1's."]
    return "\n".join(lines)


def comparison_blueprint(labels: Sequence[str],
                         data: dict[str, np.ndarray] | None = None) -> rrb.Blueprint:
    """Results on the left; tracking, error, z1/k_a and input overlaid per axis.

    ``data`` (entity -> (N, S) values, all on the first run's steps) places every legend
    where it covers no data (:func:`~twin.recording.blueprint.legend_placement`)."""
    u = ANGLE_UNIT
    runs = [f"{COMPARE}/{i}" for i in range(len(labels))]

    def view(name: str, leaf: str, *, reference: bool = False,
             fixed: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
        contents = ([f"{COMPARE}/reference/{leaf.rsplit('/', 1)[1]}"] if reference else [])
        contents += [f"{run}/{leaf}" for run in runs]
        corner, y_range = rrb.Corner2D.RightTop, fixed
        blocks = [data[c] for c in contents if data is not None and c in data]
        if blocks:
            n = min(len(b) for b in blocks)
            placed = legend_placement(np.concatenate([b[:n] for b in blocks], axis=1),
                                      len(runs) + (2 if reference else 0), fixed)
            corner, y_range = placed.corner, placed.y_range
        return rrb.TimeSeriesView(
            name=name, origin="/", contents=contents, plot_legend=rrb.PlotLegend(corner),
            axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range))

    grid = [view(f"{ax} tracking [{u}]", f"tracking/{ax}", reference=True) for ax in AXES]
    grid += [view(f"{ax} error z1 [{u}]", f"error/{ax}") for ax in AXES]
    grid += [view(f"{ax} z1 / k_a [1]", f"error_ka/{ax}", fixed=(-1.1, 1.1)) for ax in AXES]
    grid += [view(f"{ax} input tau [V]", f"input/{ax}") for ax in AXES]
    results = rrb.TextDocumentView(name="results", origin=_RESULTS)
    return rrb.Blueprint(
        rrb.Horizontal(results, rrb.Grid(*grid, grid_columns=2), column_shares=[2, 5]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIME))


def _run_colour(meta: dict[str, Any], i: int, used: set[tuple[int, int, int]]
                ) -> tuple[int, int, int]:
    """The law's registry colour for its first run, a palette colour for the others (and
    for plugin laws)."""
    entry = _builtin_entry(meta)
    colour = None if entry is None else _TAB10.get(entry.colour)
    if colour is None or colour in used:
        colour = next((c for c in RUN_COLOURS if c not in used), RUN_COLOURS[i % 6])
    used.add(colour)
    return colour


def _send(rec: rr.RecordingStream, path: str, run: Recording, block: np.ndarray) -> None:
    rec.send_columns(path, indexes=[rr.TimeColumn(STEP, sequence=run.steps),
                                    rr.TimeColumn(TIME, duration=np.nan_to_num(run.time_s))],
                     columns=rr.Scalars.columns(scalars=block))


def write_comparison(paths: Sequence[Path], out: Path, *,
                     recording_id: str | None = None) -> Path:
    """Write the comparison recording of the runs in ``paths`` to ``out``.

    It is written beside ``out`` and renamed to ``out`` when whole
    (:func:`~twin.recording.replay.written_whole`): an error or Ctrl-C leaves an earlier
    ``out`` as it was.

    Raises
    ------
    RecordingError
        If fewer than two files are given, or one cannot be read or holds no steps.
    """
    if len(paths) < 2:
        raise RecordingError(f"a comparison needs two or more recordings, got {len(paths)}")
    recs = [load_recording(p) for p in paths]
    for path, r in zip(paths, recs, strict=True):   # an unfinished file cut before its first
        if r.n < 1:                                  # chunk: nothing to draw, nothing to rank
            raise RecordingError(f"{path}: the recording holds no steps: nothing to compare")
    labels = [run_label(r) for r in recs]
    seen: dict[str, int] = {}
    for i, lab in enumerate(labels):  # two runs of the same law: tell them apart
        seen[lab] = seen.get(lab, 0) + 1
        if seen[lab] > 1 or labels.count(lab) > 1:
            labels[i] = f"{lab} ({Path(paths[i]).stem})"
    summaries = [run_summary(r) for r in recs]
    out = Path(out)
    # entity -> (run, style, (N, S) values)
    entities: dict[str, tuple[Recording, rr.SeriesLines, np.ndarray]] = {}
    first = recs[0]
    for ax in AXES:
        ref = first.pair("/tracking/{ax}:y_d")[:, AXES.index(ax)] * DEG_PER_RAD
        k_a = float(np.asarray(first.meta.get("k_a") or [np.inf] * 2)[AXES.index(ax)])
        entities[f"{COMPARE}/reference/{ax}"] = (
            first, rr.SeriesLines(names=["y_d (run 1)", "±k_a", "±k_a"],
                                  colors=[(30, 30, 30), _BOUND, _BOUND], widths=[1.0, 1.0, 1.0]),
            np.stack([ref, ref + k_a * DEG_PER_RAD, ref - k_a * DEG_PER_RAD], axis=1))
    used: set[tuple[int, int, int]] = set()
    for i, (run, label) in enumerate(zip(recs, labels, strict=True)):
        colour = _run_colour(run.meta, i, used)
        k_a = np.asarray(run.meta.get("k_a") or [np.inf] * 2, dtype=float)
        width = 2.5 if i == 0 else 1.2  # the first run under the others stays visible
        for j, ax in enumerate(AXES):
            z1 = run.pair("/error/{ax}:z1")[:, j]
            series = {
                f"tracking/{ax}": (run.pair("/tracking/{ax}:measured")[:, j] * DEG_PER_RAD,
                                   None),
                f"error/{ax}": (z1 * DEG_PER_RAD, "minmax"),
                f"error_ka/{ax}": (z1 / k_a[j], "minmax"),
                f"input/{ax}": (run.pair("/input/{ax}:tau")[:, j], "minmax"),
            }
            for leaf, (values, policy) in series.items():
                entities[f"{COMPARE}/{i}/{leaf}"] = (
                    run, rr.SeriesLines(names=[f"{i + 1}: {label}"], colors=[colour],
                                        widths=[width], aggregation_policy=policy),
                    values[:, None])
    blueprint = comparison_blueprint(labels, {e: v for e, (_, _, v) in entities.items()})
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
    with written_whole(out) as part:   # Ctrl-C or an error keeps an earlier ``out``
        rec.save(str(part), default_blueprint=blueprint)
        try:
            for path, (run, style, values) in entities.items():
                rec.log(path, style, static=True)
                _send(rec, path, run, values)
            rec.log(_RESULTS, rr.TextDocument(_results_markdown(labels, recs, summaries),
                                              media_type=rr.MediaType.MARKDOWN), static=True)
        finally:
            rec.flush(timeout_sec=30.0)
            rec.disconnect()
    return out
