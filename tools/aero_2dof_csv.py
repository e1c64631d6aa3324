"""Write an AERO-style 2-DOF open-loop log (CSV) from a hidden physical rig, for benches.

The log is of the kind issue 19's judge re-simulates (unit F's 2-DOF open loop): both axes
free, from rest, ``--pre-roll`` s at 0 V, then ``--volts`` on the main rotor, then the same
on the tail rotor (the main at 0 V), ``--duration`` s in all, at the rig's rate (500 Hz on the
AERO). The angles are the twin's, zeroed at the start (an incremental encoder), with white
noise (``--noise-rad``) and the encoders' quantisation.

The "rig" is :class:`~twin.plant.twin.Twin` on the hidden parameters (by default the
published unit-F file, ``docs/calibration/quanser-aero-unitF.toml``).

Usage::

    python tools/aero_2dof_csv.py OUT.csv [--params HIDDEN.toml] [--volts 10]
        [--duration 35] [--pre-roll 1] [--noise-rad 2e-4] [--seed 0]

then::

    heli2dof calibrate OUT.csv --params quanser-aero \\
        --columns time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle \\
        --out fit.toml
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from twin.plant.params import load_params
from twin.plant.twin import Twin

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_HIDDEN = ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"


def write_log(out: Path, params: Path = DEFAULT_HIDDEN, *, volts: float = 10.0,
              duration: float = 35.0, pre_roll: float = 1.0, noise_rad: float = 2e-4,
              seed: int = 0) -> int:
    """Write the log; return its number of samples."""
    p = load_params(params)
    tw = Twin(p, backlash=True)
    tw.reset(theta=float(p.rest_pitch), psi=0.0, theta_dot=0.0, psi_dot=0.0)
    n = int(round(duration * p.control_rate_hz)) + 1
    t = np.arange(n) * p.control_period
    half = pre_roll + 0.5 * (duration - pre_roll)
    u = np.zeros((n, 2))
    u[(t >= pre_roll) & (t < half), 0] = volts
    u[t >= half, 1] = volts
    x = np.empty((n, 2))
    x0 = np.array(tw.state[:2])
    x[0] = 0.0
    for k in range(n - 1):
        tw.step(u[k])
        x[k + 1] = np.array(tw.state[:2]) - x0
    rng = np.random.default_rng(seed)
    if noise_rad > 0:
        x += rng.normal(0.0, noise_rad, x.shape)
    q = np.asarray(p.encoder_resolution, dtype=float)
    x = np.where(q > 0, np.round(x / np.where(q > 0, q, 1.0)) * q, x)
    write_angles_csv(out, t, u, x)
    return n


def write_angles_csv(out: Path, t: np.ndarray, u: np.ndarray, x: np.ndarray) -> None:
    """Write a 2-DOF log as the real unit F logs are laid out: ``time`` (s), the two
    voltages (V) and the two angles (rad), one row per sample of ``t`` (``u``, ``x``:
    (n, 2))."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "pitch_voltage", "yaw_voltage", "pitch_angle", "yaw_angle"])
        for k in range(len(t)):
            w.writerow([f"{t[k]:.6f}", f"{u[k, 0]:.4f}", f"{u[k, 1]:.4f}",
                        f"{x[k, 0] + 0.0:.7f}", f"{x[k, 1] + 0.0:.7f}"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--params", type=Path, default=DEFAULT_HIDDEN, help="hidden rig (TOML)")
    ap.add_argument("--volts", type=float, default=10.0, help="main, then tail voltage, V")
    ap.add_argument("--duration", type=float, default=35.0, help="length of the log, s")
    ap.add_argument("--pre-roll", type=float, default=1.0, help="0 V before the main, s")
    ap.add_argument("--noise-rad", type=float, default=2e-4,
                    help="white noise on the angles before quantisation, rad")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    n = write_log(args.out, args.params, volts=args.volts, duration=args.duration,
                  pre_roll=args.pre_roll, noise_rad=args.noise_rad, seed=args.seed)
    print(f"{args.out}: {n} samples, {args.volts:g} V main from {args.pre_roll:g} s, then "
          f"{args.volts:g} V tail, {args.duration:g} s")


if __name__ == "__main__":
    main()
