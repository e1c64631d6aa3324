"""Score a parameter file against unit F's static thrust table (steady pitch and rotor speed).

The table (``../shared/data/aero/finn_aero_static_thrust_table.csv.gz``, PROVENANCE.md) holds
the steady pitch angle and motor speed of the original AERO for each motor alone at 0-18 V.
Each row at ``--min-volts`` and more is re-run on the twin: ``Twin(FILE, lock="yaw")`` from
rest at the row's voltage for ``--seconds`` (25 s), the last 5 s averaged. Printed per motor:
the steady pitch at 10 V (table / twin), and the RMS errors of pitch and speed over the rows.

Usage::

    python tools/aero_table_check.py docs/calibration/quanser-aero-unitF.toml \\
        [--table ../shared/data/aero/finn_aero_static_thrust_table.csv.gz]
"""

from __future__ import annotations

import argparse
import csv
import gzip
from pathlib import Path

import numpy as np

from twin.plant.params import load_params
from twin.plant.twin import Twin

ROOT = Path(__file__).resolve().parent.parent
#: ../shared/data/aero beside the project (or beside the worktrees' folder)
TABLE = next((d for d in (ROOT.parent / "shared", ROOT.parent.parent / "shared")
              if d.is_dir()), ROOT.parent / "shared") / "data" / "aero" / \
    "finn_aero_static_thrust_table.csv.gz"


def steady(params, vp: float, vy: float, seconds: float) -> tuple[float, np.ndarray]:
    """Mean pitch (rad) and rotor speeds (rad/s) over the last 5 s of ``seconds`` at
    constant voltages from rest, yaw locked."""
    tw = Twin(params, lock="yaw")
    tw.reset(0.0, 0.0)
    n = int(round(seconds * params.control_rate_hz))
    tail = int(round(5.0 * params.control_rate_hz))
    th, w = [], []
    for k in range(n):
        tw.step([vp, vy])
        if k >= n - tail:
            th.append(tw.state[0])
            w.append(np.array(tw.rotor_speed))
    return float(np.mean(th)), np.mean(w, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("params", type=Path)
    ap.add_argument("--table", type=Path, default=TABLE)
    ap.add_argument("--min-volts", type=float, default=5.0)
    ap.add_argument("--seconds", type=float, default=25.0)
    args = ap.parse_args()
    p = load_params(args.params)
    with gzip.open(args.table, "rt") as fh:
        rows = list(csv.DictReader(fh))
    for motor, ch in (("main", 0), ("tail", 1)):
        got = []
        for r in rows:
            if r["motor"] != motor:
                continue
            vp, vy = float(r["pitch_voltage"]), float(r["yaw_voltage"])
            v = vp if ch == 0 else vy
            if v < args.min_volts:
                continue
            th, w = steady(p, vp, vy, args.seconds)
            got.append((v, float(r["equilibrium_pitch_rad"]), th,
                        float(r["motor_speed_rad_s"]), float(w[ch])))
        g = np.array(got)
        at10 = g[np.isclose(g[:, 0], 10.0)]
        ten = (f"pitch at 10 V table/twin {at10[0, 1]:.3f}/{at10[0, 2]:.3f} rad; "
               if len(at10) else "")
        print(f"{motor} rotor, {len(g)} rows {g[0, 0]:g}-{g[-1, 0]:g} V: {ten}RMS error "
              f"pitch {np.sqrt(np.mean((g[:, 1] - g[:, 2]) ** 2)):.4f} rad, speed "
              f"{np.sqrt(np.mean((g[:, 3] - g[:, 4]) ** 2)):.1f} rad/s")


if __name__ == "__main__":
    main()
