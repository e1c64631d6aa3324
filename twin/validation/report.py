"""What ``heli2dof validate`` writes: tables, PNG overlays and the overlay recording.

The overlay recording goes through the compare mode (:func:`twin.recording.compare.
write_comparison`): the rig's log is first written as a recording of this project (its
samples played back through :func:`~twin.run.loop.run_closed_loop` into the recorder, see
:class:`LogPlayback`), beside the twin's run; the comparison holds both in one view.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference
from twin.hal.base import RigBase, StateSample
from twin.plant.params import HeliParams
from twin.text import counted
from twin.validation.logs import ClosedLoopLog
from twin.validation.validate import AXES, Comparison, SampledReference

__all__ = ["LogPlayback", "write_rig_recording", "write_overlay", "write_figures",
           "tables_text", "report_markdown", "source_text", "start_text"]

DEG = 180.0 / np.pi


class LogPlayback(RigBase):
    """The rig's log as a rig and a law: sample ``k`` is read, its voltage "applied".

    ``run_closed_loop(playback, playback, reference, duration)`` into a recorder writes the
    log as a recording of this project (``controller`` ``rig log``)."""

    name = "rig log"

    def __init__(self, log: ClosedLoopLog, params: HeliParams) -> None:
        self.lg = log
        self.params = params
        self.period = log.period
        self.dt = log.period
        self.k = 0

    # the rig
    def open(self) -> None:
        self.k = 0

    def arm(self) -> None:
        pass

    def read(self) -> StateSample:
        k = min(self.k, self.lg.n - 1)
        y = np.nan_to_num(self.lg.log.y[k])
        state = np.array([y[0], y[1], 0.0, 0.0])
        return StateSample(k, float(self.lg.log.t[k]), state, self.lg.log.u[k].copy(),
                           state.copy(), {})

    def write(self, u_d: np.ndarray) -> None:
        self.last_sent = u_d
        self.k += 1

    def disarm(self) -> None:
        pass

    def close(self) -> None:
        pass

    # the law
    def reset(self) -> None:
        pass

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        return ControlOutput(self.lg.log.u[min(self.k, self.lg.n - 1)].copy())

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "log": str(self.lg.path)}


def write_rig_recording(log: ClosedLoopLog, params: HeliParams, out: Path) -> Path:
    """The rig's log as a recording of this project at ``out``."""
    from twin.recording.recorder import recorder_for_cli
    from twin.run.loop import run_closed_loop
    from twin.run.scenario import run_metadata

    play = LogPlayback(log, params.replace(name=f"rig log {log.path.name}"))
    reference = SampledReference(log.period, log.y_d, log.yd_dot, log.yd_ddot, str(log.path))
    meta = run_metadata(controller=play, plant=play.params, nominal=play.params,
                        reference=reference, duration=log.n * log.period,
                        rig_uri=f"log:{log.path}", backlash=False, seed=None)
    meta["k_a"] = [np.inf, np.inf]
    sink = recorder_for_cli(rrd_path=out, model_params=play.params)
    run_closed_loop(play, play, reference, log.n * log.period, sink=sink, meta=meta)
    return out


def write_overlay(rig_rrd: Path, twin_rrd: Path, out: Path) -> Path:
    """The comparison recording of the rig's log and the twin's run (compare mode)."""
    from twin.recording.compare import write_comparison

    return write_comparison([rig_rrd, twin_rrd], out)


def write_figures(cmp: Comparison, folder: Path, title: str) -> list[Path]:
    """``angles.png`` and ``voltages.png``: rig, twin (and reference) per axis; each written
    beside and renamed when whole (an error keeps an earlier figure)."""
    import matplotlib

    from twin.recording.replay import written_whole

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, rig, twin, unit, scale in (
            ("angles", cmp.rig_angle, cmp.twin_angle, "deg", DEG),
            ("voltages", cmp.rig_voltage, cmp.twin_voltage, "V", 1.0)):
        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for i, ax in enumerate(AXES):
            a = axs[i]
            if name == "angles":
                a.plot(cmp.t, cmp.y_d[:, i] * scale, color="0.3", lw=1, ls="--",
                       label="reference")
            a.plot(cmp.t, rig[:, i] * scale, color="tab:blue", lw=1.6, label="rig (log)")
            a.plot(cmp.t, twin[:, i] * scale, color="tab:orange", lw=1.1, label="twin")
            a.set_ylabel(f"{ax} [{unit}]")
            a.grid(alpha=0.3)
            a.legend(loc="best", fontsize=8)
        if cmp.twin.get("stopped_early"):
            for a in axs:
                a.axvline(cmp.t[-1], color="tab:red", lw=1)
            axs[0].set_title(f"{title}: twin stopped at {cmp.t[-1]:.3f} s "
                             f"({cmp.twin['stop_reason']})", fontsize=9)
        else:
            axs[0].set_title(title, fontsize=9)
        axs[-1].set_xlabel("time [s]")
        fig.tight_layout()
        path = folder / f"{name}.png"
        try:
            with written_whole(path) as part:   # an earlier figure kept if it fails
                fig.savefig(part, dpi=110)
        finally:
            plt.close(fig)
        out.append(path)
    return out


def _num(v: Any, fmt: str = "{:.2f}") -> str:
    if v is None:
        return "-"
    return fmt.format(v)


def _table_head(items: list[Any], empty: str, *header: str) -> list[str]:
    """A table's header lines, or the one line saying why it is empty."""
    return list(header) if items else [empty]


def tables_text(summary: dict[str, Any]) -> list[str]:
    """The summary's tables as Markdown lines (the report's and the terminal's)."""
    lines = ["| axis | angle fit [%] | angle RMS [deg] | voltage fit [%] | voltage RMS [V] |",
             "|---|---:|---:|---:|---:|"]
    for ax, f in summary["axes"].items():
        rms_deg = None if f["angle_rms_rad"] is None else f["angle_rms_rad"] * DEG
        lines.append(f"| {ax} | {_num(f['angle_fit_pct'], '{:.1f}')} | {_num(rms_deg, '{:.3f}')}"
                     f" | {_num(f['voltage_fit_pct'], '{:.1f}')} | "
                     f"{_num(f['voltage_rms_v'], '{:.3f}')} |")
    lines.append("")
    lines += _table_head(summary["steps"], "no reference step in the log (its reference never "
                         "jumps between held values): no step figures",
                         "| step | axis | to [deg] | overshoot rig / twin [%] | settling (2 %) "
                         "rig / twin [s] | steady-state error rig / twin [deg] |",
                         "|---|---|---:|---:|---:|---:|")
    for s in summary["steps"]:
        r, w = s["rig"], s["twin"]

        def ss(d: dict[str, Any]) -> str:
            v = d["steady_state_error_rad"]
            return _num(None if v is None else v * DEG, "{:.2f}")

        lines.append(f"| t = {s['t_s']:.3f} s | {s['axis']} | {s['to_rad'] * DEG:.1f} | "
                     f"{_num(r['overshoot_pct'], '{:.1f}')} / "
                     f"{_num(w['overshoot_pct'], '{:.1f}')} | "
                     f"{_num(r['settling_s'])} / {_num(w['settling_s'])} | "
                     f"{ss(r)} / {ss(w)} |")
    lines.append("")
    lines += _table_head(summary["holds"], "no hold phase in the log (its reference is never "
                         "constant on both axes for 10 samples): no hold-phase voltages",
                         "| hold phase [s] | reference [deg] | rig mean V (pitch, yaw) | "
                         "twin mean V | difference [%] |", "|---|---|---:|---:|---:|")
    for h in summary["holds"]:
        ref = ", ".join(f"{v * DEG:.1f}" for v in h["reference_rad"])
        lines.append(f"| {h['t_start_s']:.2f} - {h['t_end_s']:.2f} | {ref} | "
                     + ", ".join(f"{v:.2f}" for v in h["rig_mean_v"]) + " | "
                     + ", ".join(f"{v:.2f}" for v in h["twin_mean_v"]) + " | "
                     + ", ".join(_num(v, "{:+.1f}") for v in h["difference_pct"]) + " |")
    return lines


def source_text(summary: dict[str, Any]) -> str | None:
    """What was compared, where the log is the twin's own run (None for a rig's log)."""
    src = summary.get("log_source") or {}
    if src.get("kind") != "twin":
        return None
    what = (f"LOG is the twin's own run ({src.get('controller') or '?'} on "
            f"{src.get('params') or '?'}, rig {src.get('rig') or 'sim:'}), not a rig's log: ")
    if src.get("same_params_and_law"):
        return what + ("validate re-ran the same twin with the same law, a reproduction check "
                       "(a fit of 100 % is expected), not a validation against a rig")
    return what + (f"validate compared {summary['controller']} on the twin of "
                   f"{summary['params']} with that twin's run: two twins, not a twin against a "
                   "rig")


def start_text(summary: dict[str, Any]) -> str | None:
    """How the log starts, in one line (None where there is nothing to say)."""
    import math

    start = summary.get("start") or {}
    if (summary.get("log_source") or {}).get("kind") == "twin":
        pose = start.get("rig_pose_rad")
        if not pose:
            return None
        return (f"the log starts where simulate placed the twin (pitch "
                f"{math.degrees(pose[0]):.2f}, yaw {math.degrees(pose[1]):.2f} deg), in the "
                "twin's own frame: no rest-pose check")
    if start.get("twin_rests_with_rig") is False:
        rig = start["rig_pose_rad"]
        worst = [max(0.0 if d is None else d for d in pair) for pair in
                 zip(start["drift_rad"] or [None, None],
                     start["rest_drift_rad"] or [None, None], strict=True)]
        return (f"WARNING: the twin does not rest where the rig rested: it leaves the log's "
                f"first pose (pitch {math.degrees(rig[0]):.2f}, yaw {math.degrees(rig[1]):.2f} "
                f"deg) by {math.degrees(worst[0]):.2f} / {math.degrees(worst[1]):.2f} deg at "
                f"0 V (--params rests at pitch "
                f"{math.degrees(start['plant_rest_pitch_rad'] or 0.0):.2f} deg); a log zeroed "
                f"at the rig's rest pose needs its angles in the twin's frame")
    if start.get("at_rest"):
        return (f"the rig started at rest (motors off {start['rest_s']:.3f} s); the twin "
                f"rests there too")
    return None


def report_markdown(summary: dict[str, Any]) -> str:
    """``report.md``: the run's names, the twin's outcome and the tables."""
    twin = summary["twin"]
    stop = ("completed" if not twin["stopped_early"]
            else f"**stopped at {twin['stopped_at_s']:.3f} s: {twin['stop_reason']}** (the "
                 "rig's log and the twin's run are compared up to the stop)")
    substeps = counted(summary['physics_substeps'], 'physics step')
    lines = [f"# Validation: `{summary['controller']}` on `{summary['params']}`", "",
             f"- log: `{summary['log']}` ({counted(summary['samples'], 'sample')} compared, "
             f"{summary['duration_s']:.3f} s at {summary['sample_rate_hz']:g} Hz)",
             f"- twin: structure {summary['structure']}, backlash "
             f"{'on' if summary['backlash'] else 'off'}, {substeps} per sample; "
             f"outcome: {stop}",
             f"- x(0) = {[round(v, 6) for v in summary['initial_state']]}"]
    start = summary.get("start") or {}
    source = source_text(summary)
    if source is not None:
        lines.append(f"- **{source}**")
        lines.append(f"- start: {start_text(summary)}")
    elif start.get("twin_rests_with_rig") is False:
        lines.append("- start: **the twin does not rest where the rig rested** (rest drift "
                     f"{start.get('rest_drift_rad')} rad, run drift {start.get('drift_rad')} "
                     f"rad; --params rests at pitch {start.get('plant_rest_pitch_rad')} rad)")
    elif start.get("at_rest"):
        lines.append(f"- start: at rest (motors off {start['rest_s']:.3f} s); the twin rests "
                     "there too")
    lines.append("")
    lines += tables_text(summary)
    files = summary.get("files") or {}
    if files:
        lines += ["", "## files", ""]
        lines += [f"- {k}: `{v}`" for k, v in files.items() if v]
    return "\n".join(lines) + "\n"
