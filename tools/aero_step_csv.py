"""Write a Quanser-AERO-style pitch-step log (CSV) from a hidden rig, for calibration tests.

The log looks like a real AERO experiment exported from QUARC:

* yaw locked; a zero-voltage pre-roll (``--pre-roll``), then a constant pitch voltage
  (``--volts``, 16.5 V) for ``--duration`` (30 s);
* 1 kHz; columns ``time, pitch_voltage, pitch_angle`` (s, V, rad), and with
  ``--extra-columns`` the yaw channel's ``yaw_voltage, yaw_angle`` as well;
* the angle as the rig's incremental encoder reports it: zero where the rig hung when the
  log started (``--encoder-zero rest``; ``level`` reads the absolute angle instead),
  white noise (``--noise-rad``) and the encoder's quantisation (2048 counts/rev on the
  AERO); optionally in degrees (``--degrees``) or with the opposite sign (``--flip``);
* the time from ``--t0`` (QUARC's clock need not start at 0), with ``--time-jitter``
  (uniform, s) on every stamp.

The "rig" is the twin with the hidden parameters (``docs/calibration/aero-hidden.toml`` by
default) driven through the HAL (``sim:``, yaw locked) from its hanging rest.

Usage::

    python tools/aero_step_csv.py OUT.csv [--params HIDDEN.toml] [--volts 16.5]
        [--duration 30] [--pre-roll 1] [--noise-rad 2e-4] [--t0 0] [--time-jitter 0]
        [--encoder-zero rest|level] [--degrees] [--flip] [--extra-columns]

then (docs/calibration.md, section 7)::

    heli2dof calibrate OUT.csv --params paper --lock yaw \\
        --columns time=time,Vp=pitch_voltage,theta=pitch_angle --out aero.toml
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from controllers.base import ControlOutput
from controllers.excitation import ExcitationController
from controllers.references import make_reference
from twin.hal import open_rig
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_HIDDEN = ROOT / "docs" / "calibration" / "aero-hidden.toml"


class _PreRolledStep:
    """Zero volts for ``pre_roll`` seconds, then the step (the excitation controller)."""

    def __init__(self, step: ExcitationController, pre_roll: float) -> None:
        self.step, self.pre_roll = step, pre_roll
        self.name, self.dt = step.name, step.dt

    def reset(self) -> None:
        self.step.reset()

    def describe(self) -> dict:
        return {**self.step.describe(), "pre_roll_s": self.pre_roll}

    def compute(self, t, measured_state, reference) -> ControlOutput:
        out = self.step.compute(t, measured_state, reference)
        if t < self.pre_roll - 1e-9:
            return ControlOutput(np.zeros(2), out.diagnostics)
        return out

    def __getattr__(self, name):
        return getattr(self.step, name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=DEFAULT_HIDDEN, help="hidden rig (TOML)")
    ap.add_argument("--volts", type=float, default=16.5, help="pitch step voltage, V")
    ap.add_argument("--duration", type=float, default=30.0, help="length of the step, s")
    ap.add_argument("--pre-roll", type=float, default=1.0,
                    help="zero-voltage time before the step, s")
    ap.add_argument("--noise-rad", type=float, default=2e-4,
                    help="white noise added to the angle before quantisation, rad")
    ap.add_argument("--rate-hz", type=float, default=None,
                    help="sample rate, Hz (default: the hidden rig's, 1 kHz)")
    ap.add_argument("--t0", type=float, default=0.0, help="time stamp of the first sample, s")
    ap.add_argument("--time-jitter", type=float, default=0.0,
                    help="uniform jitter on every time stamp, +- s")
    ap.add_argument("--encoder-zero", choices=("rest", "level"), default="rest",
                    help="where the angle reads 0: the rig's hanging rest at the start "
                         "(an incremental encoder) or level")
    ap.add_argument("--degrees", action="store_true", help="write the angle in degrees")
    ap.add_argument("--flip", action="store_true", help="write the angle with its sign flipped")
    ap.add_argument("--extra-columns", action="store_true",
                    help="add yaw_voltage and yaw_angle columns")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rig_params = load_params(args.params)
    if args.rate_hz is not None:
        rig_params = rig_params.replace(control_rate_hz=args.rate_hz)
    # hanging at rest: gravity's torque -m g (L cos + h sin) vanishes at tan(theta) = -L/h
    rest = math.atan2(-rig_params.L, rig_params.h) if rig_params.h > 0 else \
        rig_params.rest_pitch
    rig = open_rig("sim:", params=rig_params, lock="yaw",
                   initial_state=np.array([rest, 0.0, 0.0, 0.0]), watchdog_s=None)
    step = _PreRolledStep(ExcitationController(rig_params.model(), rig_params.control_period,
                                               amplitude=(0.0, 0.0), offset=(args.volts, 0.0)),
                          args.pre_roll)
    result = run_closed_loop(step, rig, make_reference("paper"), args.pre_roll + args.duration)
    lg = result.log
    n = lg.n
    angle = lg.state_true[:n, 0].copy()
    if args.encoder_zero == "rest":
        angle -= rest
    rng = np.random.default_rng(args.seed)
    if args.noise_rad > 0:
        angle += rng.normal(0.0, args.noise_rad, n)
    q = float(rig_params.encoder_resolution[0])
    if q > 0:
        angle = np.round(angle / q) * q
    if args.flip:
        angle = -angle
    shown = np.degrees(angle) if args.degrees else angle
    t = args.t0 + lg.t[:n]
    if args.time_jitter > 0:
        t = t + rng.uniform(-args.time_jitter, args.time_jitter, n)
    header = ["time", "pitch_voltage", "pitch_angle"]
    if args.extra_columns:
        header += ["yaw_voltage", "yaw_angle"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k in range(n):
            row = [f"{t[k]:.9g}", f"{lg.u_sent[k, 0]:.4f}", f"{shown[k] + 0.0:.7f}"]
            if args.extra_columns:
                row += ["0.0000", "0.0000000"]
            w.writerow(row)
    unit = "deg" if args.degrees else "rad"
    print(f"{args.out}: {n} samples from t = {t[0]:.6g} s, {args.pre_roll:g} s at 0 V then "
          f"{args.volts:g} V for {args.duration:g} s; pitch [{unit}] from {shown[0]:.4g} to "
          f"{shown[-1]:.4g}, peak {shown.max():.4g}")


if __name__ == "__main__":
    main()
