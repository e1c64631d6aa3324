"""Re-run a rig's closed-loop experiment on the twin, with the same law, and compare.

:func:`validation_plant` puts the fitted parameters at the log's sample rate (the physics
timestep of the file is kept; the log's period must be a whole number of it);
:func:`run_twin` runs the law from the log's first sample with the log's references through
``simulate``'s path (``open_rig("sim:")``: the safety layer, encoders, limits;
:func:`~twin.run.loop.run_closed_loop`); :func:`compare` computes the figures of
:data:`SUMMARY_KEYS` on the samples both runs have (a twin stopped early is compared up to
its stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.base import Reference
from twin.errors import TwinError
from twin.plant.params import HeliParams
from twin.run.loop import RunResult, run_closed_loop
from twin.validation.logs import ClosedLoopLog

__all__ = ["ValidationError", "SampledReference", "validation_plant", "run_twin", "compare",
           "fit_percent", "step_response", "start_figures", "rest_drift", "reference_steps",
           "hold_phases", "log_source", "SUMMARY_KEYS", "Comparison", "SETTLING_BAND"]

AXES = ("pitch", "yaw")
#: Settling band, as a fraction of the step's response (y_final - y_start).
SETTLING_BAND = 0.02
#: The response's final value: the mean over this last fraction of the step's window.
FINAL_FRACTION = 0.1
#: A reference change larger than this (rad) is a step.
STEP_THRESHOLD = 1e-6
#: Voltages under this (V, both channels) count as the motors off, for the rest at the start.
REST_VOLTS = 0.05
#: The twin rests with the rig if it stays within this many encoder counts of the rig's
#: angles over the start window, and within :data:`START_TOLERANCE_RAD` at least.
START_COUNTS = 3
START_TOLERANCE_RAD = math.radians(0.5)
#: A rig still at the log's first sample rested there: the twin, left at 0 V there this
#: long, must stay within the tolerance too.
REST_CHECK_S = 0.2

#: The keys of ``heli2dof validate --summary`` (docs/validation.md repeats them).
SUMMARY_KEYS: dict[str, str] = {
    "log": "the rig's log file",
    "params": "the twin's parameter file or preset (--params)",
    "structure": "its plant structure (ideal or physical; ideal where the field is absent)",
    "controller": "--controller as given (a registry name, entry point or import path)",
    "controller_plugin": "module:Class of a plugin law, null for a built-in one",
    "gains": "every gain of the law as run",
    "sample_rate_hz": "the log's sample rate, the twin's control rate",
    "physics_substeps": "physics steps per sample (the file's timestep kept)",
    "backlash": "whether the twin modelled gear backlash",
    "samples": "samples compared (the log's, or the twin's up to its stop)",
    "duration_s": "time compared, s",
    "log_source": "what recorded the log: kind (rig: a recording of a rig's run; twin: the "
                  "twin's own run, heli2dof simulate on sim:, so the twin is compared with a "
                  "twin, not with a rig; file: a CSV or MAT log), and for a recording rig, "
                  "params and controller (the names its metadata gives) and same_params_and_law "
                  "(whether --params and --controller name the same)",
    "initial_state": "[theta, psi, theta_dot, psi_dot] of the log's first sample (the "
                     "twin's x(0))",
    "twin": "the twin's outcome: steps, stopped_early, stop_reason, breached",
    "axes": "per axis (pitch, yaw): angle_fit_pct, angle_rms_rad, voltage_fit_pct, "
            "voltage_rms_v (fit = 100 (1 - |rig - twin| / |rig - mean(rig)|))",
    "steps": "per reference step and axis: axis, t_s, from_rad, to_rad, and for rig and "
             "twin: overshoot_pct, settling_s (2 % band; null if it never settles), "
             "steady_state_error_rad (reference - final value)",
    "holds": "per hold phase (reference constant on both axes): t_start_s, t_end_s, "
             "rig_mean_v, twin_mean_v, difference_v, difference_pct [pitch, yaw] "
             "(difference_pct null where the rig's mean is under 0.1 V)",
    "start": "the first samples: at_rest (the rig was still at the first sample: rates 0), "
             "rest_s (how long the motors stayed off), rig_pose_rad and twin_pose_rad (the "
             "first sample), drift_rad (per axis, max |twin - rig| over the motors-off lead; "
             "null without one), rest_drift_rad (the twin left at 0 V at that pose for "
             "0.2 s; null if the rig was moving), tolerance_rad (3 counts, at least 0.5 deg), "
             "twin_rests_with_rig (null for a log that starts in motion), plant_rest_pitch_rad "
             "(where --params rests)",
    "takeoff": "null, or for a recording of a run that took off from rest (--start-from "
               "rest): samples and duration_s of its take-off transition, and the axes "
               "figures of the transition (axes) and of the scenario after it "
               "(scenario_axes) apart; the top-level axes cover both",
    "files": "the overlay recording, the twin's recording, PNGs and report written",
}


class ValidationError(TwinError, ValueError):
    """validate cannot run as asked (rate, parameters); one line naming the cause."""


class SampledReference:
    """The log's references as a reference generator: sample ``round(t / period)``."""

    def __init__(self, period: float, y_d: np.ndarray, yd_dot: np.ndarray,
                 yd_ddot: np.ndarray, source: str = "log") -> None:
        self.period = float(period)
        self.y_d, self.yd_dot, self.yd_ddot = (np.asarray(a, dtype=float)
                                               for a in (y_d, yd_dot, yd_ddot))
        self.source = source

    def __call__(self, t: float) -> Reference:
        k = min(max(int(round(t / self.period)), 0), len(self.y_d) - 1)
        return Reference(self.y_d[k].copy(), self.yd_dot[k].copy(), self.yd_ddot[k].copy())

    def describe(self) -> dict[str, Any]:
        return {"name": "log", "source": self.source, "samples": len(self.y_d),
                "period_s": self.period}


def validation_plant(params: HeliParams, period: float) -> HeliParams:
    """``params`` at the control rate ``1 / period`` with its physics timestep kept.

    Raises
    ------
    ValidationError
        ``period`` is not a whole number of the file's physics steps.
    """
    step = params.timestep
    ratio = period / step
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * max(ratio, 1.0):
        raise ValidationError(
            f"the log's sample period {period * 1e3:.6g} ms ({1 / period:.6g} Hz) is not a "
            f"whole number of the physics steps of --params {params.name} "
            f"({step * 1e3:.6g} ms: control_rate_hz {params.control_rate_hz:g} / "
            f"physics_substeps {params.physics_substeps}); set [timing] so that "
            f"control_rate_hz x physics_substeps is a multiple of {1 / period:.6g} Hz")
    rate = 1.0 / period
    if abs(rate - round(rate)) < 1e-6 * rate:
        rate = float(round(rate))
    return params.replace(control_rate_hz=rate, physics_substeps=n)


def run_twin(controller: Any, plant: HeliParams, log: ClosedLoopLog, *, backlash: bool,
             sink: Any = None, meta: dict[str, Any] | None = None) -> RunResult:
    """The law on the twin from the log's first sample, with the log's references."""
    from twin.hal import open_rig

    rig = open_rig("sim:", params=plant, backlash=backlash,
                   initial_state=log.log.initial_state, lock=log.log.lock)
    reference = SampledReference(log.period, log.y_d, log.yd_dot, log.yd_ddot,
                                 str(log.path))
    return run_closed_loop(controller, rig, reference, log.n * log.period, sink=sink,
                           meta=meta)


# ------------------------------------------------------------------------ figures
def fit_percent(rig: np.ndarray, twin: np.ndarray) -> float | None:
    """``100 (1 - |rig - twin| / |rig - mean(rig)|)`` (NRMSE fit); None if rig is flat."""
    den = float(np.linalg.norm(rig - np.mean(rig)))
    if den == 0.0 or not np.isfinite(den):
        return None
    return 100.0 * (1.0 - float(np.linalg.norm(rig - twin)) / den)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if len(a) else float("nan")


def reference_steps(y_d: np.ndarray) -> list[tuple[int, int]]:
    """``(axis, sample)`` of every reference step: a change over :data:`STEP_THRESHOLD`
    between samples where the reference is held on either side (a smooth reference has
    none)."""
    out = []
    for ax in range(2):
        d = np.abs(np.diff(y_d[:, ax])) > STEP_THRESHOLD
        for j in np.flatnonzero(d):
            before = j == 0 or not d[j - 1]
            after = j + 1 >= len(d) or not d[j + 1]
            if before and after:
                out.append((ax, int(j) + 1))
    return sorted(out, key=lambda p: (p[1], p[0]))


def _changes(y_d: np.ndarray, ax: int | None = None) -> np.ndarray:
    """Samples ``k`` where the reference (of ``ax``, else of either axis) differs from
    ``k - 1``."""
    d = np.abs(np.diff(y_d if ax is None else y_d[:, [ax]], axis=0)) > STEP_THRESHOLD
    return np.flatnonzero(d.any(axis=1)) + 1


def step_response(t: np.ndarray, y: np.ndarray, start: int, end: int,
                  target: float) -> dict[str, float | None]:
    """Overshoot (% of the response), 2 % settling time (s) and steady-state error (rad) of
    ``y[start:end]`` after a step to ``target``."""
    w = y[start:end]
    if len(w) < 3:
        return {"overshoot_pct": None, "settling_s": None, "steady_state_error_rad": None}
    tail = max(1, int(round(FINAL_FRACTION * len(w))))
    final = float(np.mean(w[-tail:]))
    rise = final - float(w[0])
    if abs(rise) < 1e-12:
        return {"overshoot_pct": 0.0, "settling_s": 0.0,
                "steady_state_error_rad": target - final}
    sign = math.copysign(1.0, rise)
    overshoot = max(0.0, float(np.max(sign * (w - final)))) / abs(rise) * 100.0
    outside = np.flatnonzero(np.abs(w - final) > SETTLING_BAND * abs(rise))
    if len(outside) == 0:
        settling: float | None = 0.0
    elif outside[-1] + 1 >= len(w) - tail:
        settling = None   # still outside the band in the window's final stretch
    else:
        settling = float(t[start + outside[-1] + 1] - t[start])
    return {"overshoot_pct": overshoot, "settling_s": settling,
            "steady_state_error_rad": target - final}


def hold_phases(y_d: np.ndarray, min_samples: int = 10) -> list[tuple[int, int]]:
    """``[start, end)`` sample ranges, at least ``min_samples`` long, over which the
    reference is constant on both axes."""
    edges = [0, *_changes(y_d).tolist(), len(y_d)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)
            if b - a >= min_samples]


@dataclass
class Comparison:
    """Rig and twin side by side on the ``n`` samples both have."""

    t: np.ndarray
    y_d: np.ndarray
    rig_angle: np.ndarray
    twin_angle: np.ndarray
    rig_voltage: np.ndarray
    twin_voltage: np.ndarray
    twin: dict[str, Any]
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.t)


def rest_drift(plant: HeliParams, pose: np.ndarray, *, backlash: bool,
               lock: str | None = None, seconds: float = REST_CHECK_S) -> np.ndarray:
    """The twin left alone (0 V) at ``pose`` with rates 0: its largest |measured - pose| per
    axis over ``seconds`` (0 where the pose is a rest of the twin: a stop, a hanging
    pendulum)."""
    from twin.plant.twin import Twin

    tw = Twin(plant, backlash=backlash, lock=lock)
    tw.reset(theta=float(pose[0]), psi=float(pose[1]), theta_dot=0.0, psi_dot=0.0)
    worst = np.zeros(2)
    for _ in range(max(1, int(round(seconds / plant.control_period)))):
        tw.step(np.zeros(2))
        worst = np.maximum(worst, np.abs(np.asarray(tw.measured[:2]) - pose[:2]))
    return worst


def start_figures(log: ClosedLoopLog, rig_angle: np.ndarray, twin_angle: np.ndarray,
                  rig_voltage: np.ndarray, plant: HeliParams | None = None, *,
                  backlash: bool = True) -> dict[str, Any]:
    """How the run starts: does the twin rest where the rig rested?

    The twin starts at the log's first sample. A rig still there (rates 0: on its stop, or a
    pendulum hanging) was at rest, so that pose must be a rest of the twin too: left at 0 V
    for :data:`REST_CHECK_S` it must stay within tolerance (``rest_drift_rad``). A twin that
    does not says that the log's first pose is not where ``--params`` rests (most often a
    log zeroed at the rig's rest pose, as QUARC zeroes its encoders at start, against a
    twin that rests on a stop at ``rest_pitch``). ``drift_rad`` is the run's own
    |twin - rig| over the log's motors-off lead (None without one). A log that starts in
    motion is not judged (``twin_rests_with_rig`` None)."""
    n = len(rig_angle)
    rest_pitch = None if plant is None else float(plant.rest_pitch)
    if n == 0:
        return {"at_rest": False, "rest_s": 0.0, "rig_pose_rad": None, "twin_pose_rad": None,
                "drift_rad": None, "rest_drift_rad": None, "tolerance_rad": None,
                "twin_rests_with_rig": None, "plant_rest_pitch_rad": rest_pitch}
    period = log.period
    off = np.all(np.abs(rig_voltage) < REST_VOLTS, axis=1)
    moving = np.flatnonzero(~off)
    lead = int(moving[0]) if len(moving) else n
    at_rest = bool(np.all(log.log.rate0 == 0.0))
    measured = [bool(np.isfinite(rig_angle[:, i]).all()) for i in range(2)]
    drift = None
    if at_rest and lead >= 2:   # the motors off on the rig: the twin must stay with it
        diff = np.abs(twin_angle[:lead] - rig_angle[:lead])
        drift = [float(np.max(diff[:, i])) if measured[i] else None for i in range(2)]
    quantum = np.asarray(log.log.quantum, dtype=float)
    tol = [max(START_COUNTS * float(q), START_TOLERANCE_RAD) for q in quantum]
    pose = np.nan_to_num(rig_angle[0])
    left = None
    if at_rest and plant is not None:
        worst = rest_drift(plant, pose, backlash=backlash, lock=log.log.lock)
        left = [float(worst[i]) if measured[i] else None for i in range(2)]
    checks = [d for d in (drift, left) if d is not None]
    rests = (all(d is None or d <= t for ds in checks for d, t in zip(ds, tol, strict=True))
             if at_rest and plant is not None else None)
    return {"at_rest": at_rest, "rest_s": float(lead * period),
            "rig_pose_rad": pose.tolist(), "twin_pose_rad": np.nan_to_num(twin_angle[0]).tolist(),
            "drift_rad": drift, "rest_drift_rad": left, "tolerance_rad": tol,
            "twin_rests_with_rig": rests, "plant_rest_pitch_rad": rest_pitch}


def _axes(rig_angle: np.ndarray, twin_angle: np.ndarray, rig_voltage: np.ndarray,
          twin_voltage: np.ndarray) -> dict[str, dict[str, float | None]]:
    """Per axis: the fit and RMS error of the angles and of the voltages."""
    n = len(rig_angle)
    axes = {}
    for i, ax in enumerate(AXES):
        measured = bool(np.isfinite(rig_angle[:, i]).all()) and n > 0
        axes[ax] = {
            "angle_fit_pct": fit_percent(rig_angle[:, i], twin_angle[:, i]) if measured
            else None,
            "angle_rms_rad": rms(rig_angle[:, i] - twin_angle[:, i]) if measured else None,
            "voltage_fit_pct": fit_percent(rig_voltage[:, i], twin_voltage[:, i]) if n
            else None,
            "voltage_rms_v": rms(rig_voltage[:, i] - twin_voltage[:, i]),
        }
    return axes


def log_source(log: ClosedLoopLog) -> dict[str, str]:
    """:data:`SUMMARY_KEYS` ``log_source``: what recorded ``log``."""
    if log.recorded_by is None:
        return {"kind": "file"}
    return {"kind": "twin" if log.recorded_by_twin else "rig", **log.recorded_by}


def compare(log: ClosedLoopLog, result: RunResult, plant: HeliParams | None = None, *,
            backlash: bool = True) -> Comparison:
    """The figures of :data:`SUMMARY_KEYS` ``axes``, ``steps``, ``holds`` and ``twin``."""
    n = min(log.n, result.steps)
    lg = result.log
    t = log.log.t[:n]
    twin_angle = lg.state_measured[:n, :2]
    twin_voltage = lg.u_sent[:n]
    rig_angle, rig_voltage = log.log.y[:n], log.log.u[:n]
    y_d = log.y_d[:n]
    from controllers.errors import ConstraintBreach

    breached = isinstance(result.error, ConstraintBreach)
    twin = {"steps": int(result.steps), "stopped_early": bool(result.stopped_early),
            "stop_reason": result.stop_reason, "breached": breached,
            "stopped_at_s": float(result.steps * log.period) if result.stopped_early
            else None}
    axes = _axes(rig_angle, twin_angle, rig_voltage, twin_voltage)
    k0 = min(log.takeoff_samples, n)
    takeoff = None
    if k0 > 0:
        takeoff = {"samples": int(k0), "duration_s": float(k0 * log.period),
                   "axes": _axes(rig_angle[:k0], twin_angle[:k0], rig_voltage[:k0],
                                 twin_voltage[:k0]),
                   "scenario_axes": _axes(rig_angle[k0:], twin_angle[k0:],
                                          rig_voltage[k0:], twin_voltage[k0:])}
    steps = []
    marks = reference_steps(log.y_d)
    for ax, k in marks:
        if k >= n - 2:
            continue
        later = [kk for kk in _changes(log.y_d, ax) if kk > k]
        end = min(later[0] if later else log.n, n)
        row: dict[str, Any] = {"axis": AXES[ax], "t_s": float(log.log.t[k]),
                               "from_rad": float(log.y_d[k - 1, ax]),
                               "to_rad": float(log.y_d[k, ax])}
        for who, y in (("rig", rig_angle), ("twin", twin_angle)):
            row[who] = step_response(t, y[:, ax], k, end, float(log.y_d[k, ax]))
        steps.append(row)
    holds = []
    for a, b in hold_phases(log.y_d):
        b = min(b, n)
        if b - a < 2:
            continue
        rm = rig_voltage[a:b].mean(axis=0)
        tm = twin_voltage[a:b].mean(axis=0)
        diff = tm - rm
        pct = [float(100 * d / abs(r)) if abs(r) >= 0.1 else None
               for d, r in zip(diff, rm, strict=True)]
        holds.append({"t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                      "reference_rad": log.y_d[a].tolist(),
                      "rig_mean_v": rm.tolist(), "twin_mean_v": tm.tolist(),
                      "difference_v": diff.tolist(), "difference_pct": pct})
    out = Comparison(t, y_d, rig_angle, twin_angle, rig_voltage, twin_voltage, twin)
    start = start_figures(log, rig_angle, twin_angle, rig_voltage, plant,
                          backlash=backlash)
    out.figures = {"log_source": log_source(log), "samples": int(n),
                   "duration_s": float(n * log.period), "twin": twin, "start": start,
                   "takeoff": takeoff, "axes": axes, "steps": steps, "holds": holds}
    return out
