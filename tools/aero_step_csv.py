"""Write a Quanser-AERO-style pitch-step log (CSV) from a hidden rig, for calibration tests.

The log has the format of a real AERO experiment: yaw locked, a constant pitch voltage
from rest for the whole run, 1 kHz, columns ``time, pitch_voltage, pitch_angle`` in s, V
and rad, the angle quantised by the rig's pitch encoder (2048 counts/rev on the AERO).
The "rig" is the twin with the hidden parameters (``docs/calibration/aero-hidden.toml`` by
default) driven through the HAL (``sim:``, yaw locked) by the excitation controller.

Usage::

    python tools/aero_step_csv.py OUT.csv [--params HIDDEN.toml] [--volts 16.5]
        [--duration 30] [--noise-rad 0]

then::

    heli2dof calibrate OUT.csv --params paper --lock yaw \\
        --columns time=time,Vp=pitch_voltage,theta=pitch_angle --out aero.toml
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from controllers.excitation import ExcitationController
from controllers.references import make_reference
from twin.hal import open_rig
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_HIDDEN = ROOT / "docs" / "calibration" / "aero-hidden.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=DEFAULT_HIDDEN, help="hidden rig (TOML)")
    ap.add_argument("--volts", type=float, default=16.5, help="pitch step voltage, V")
    ap.add_argument("--duration", type=float, default=30.0, help="log length, s")
    ap.add_argument("--noise-rad", type=float, default=0.0,
                    help="white noise added to the angle before quantisation, rad")
    ap.add_argument("--rate-hz", type=float, default=None,
                    help="sample rate, Hz (default: the hidden rig's, 1 kHz)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rig_params = load_params(args.params)
    if args.rate_hz is not None:
        rig_params = rig_params.replace(control_rate_hz=args.rate_hz)
    hanging = np.zeros(4)   # at rest, hanging level (the AERO's pitch rest)
    rig = open_rig("sim:", params=rig_params, lock="yaw", initial_state=hanging,
                   watchdog_s=None)
    step = ExcitationController(rig_params.model(), rig_params.control_period,
                                amplitude=(0.0, 0.0), offset=(args.volts, 0.0))
    result = run_closed_loop(step, rig, make_reference("paper"), args.duration)
    lg = result.log
    n = lg.n
    angle = lg.state_true[:n, 0].copy()
    rng = np.random.default_rng(args.seed)
    if args.noise_rad > 0:
        angle += rng.normal(0.0, args.noise_rad, n)
    q = float(rig_params.encoder_resolution[0])
    if q > 0:
        angle = np.round(angle / q) * q
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "pitch_voltage", "pitch_angle"])
        for t, v, a in zip(lg.t[:n], lg.u_sent[:n, 0], angle, strict=True):
            w.writerow([f"{t:.6g}", f"{v:.4f}", f"{a + 0.0:.7f}"])
    print(f"{args.out}: {n} samples, {args.volts:g} V step, peak pitch "
          f"{np.degrees(angle.max()):.1f} deg, final {np.degrees(angle[-1]):.1f} deg")


if __name__ == "__main__":
    main()
