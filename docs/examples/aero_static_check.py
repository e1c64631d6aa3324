"""The static check of docs/validation.md: a physical twin's torques at a rig's steady hold.

A closed-loop log that ends holding still (a PD's or PID's hold phase) gives one static point
of the rig: the pose and the mean voltages that hold it. At that pose and those voltages, with
each rotor at its steady speed (``twin.plant.rotors.steady_speed``), a physical parameter file
gives the torques on the pitch hinge (main thrust x arm, the tail motor's reaction, gravity)
and on the yaw hinge (tail thrust x arm x cos(pitch), the main motor's reaction); their net
says how far the file is from holding where the rig held, and the factor on the main rotor's
forward thrust that would balance pitch. No law and no simulation are involved.

    python docs/examples/aero_static_check.py LOG.csv PARAMS [--from 15] \\
        [--columns time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle]

(the log's columns as calibrate reads them, defaults for unit F's log.)
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from twin.calibration.logs import parse_columns, read_log
from twin.plant.params import load_params
from twin.plant.rotors import steady_speed

DEFAULT_COLUMNS = "time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle"


def torques(p, theta: float, vp: float, vy: float) -> dict[str, float]:
    """The steady torques (N m) of parameter set ``p`` at pitch ``theta`` with ``vp``, ``vy``."""
    wp = steady_speed(vp, p.motor_gain_pitch, p.motor_emf_pitch, p.drag_pitch)
    wy = steady_speed(vy, p.motor_gain_yaw, p.motor_emf_yaw, p.drag_yaw)
    ratio = 1.0 if wp >= 0 else getattr(p, "thrust_reverse_pitch", 1.0)
    main = p.rotor_arm_pitch * p.thrust_pitch * ratio * wp * abs(wp)
    tail = p.drag_yaw * wy * abs(wy)
    gravity = -p.m * p.g * (p.L * math.cos(theta) + p.h * math.sin(theta))
    yaw = (p.rotor_arm_yaw * p.thrust_yaw * wy * abs(wy)
           - p.drag_pitch * wp * abs(wp)) * math.cos(theta)
    return {"main": main, "tail": tail, "gravity": gravity, "pitch_net": main + tail + gravity,
            "yaw_net": yaw, "wp": wp, "wy": wy}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("params")
    ap.add_argument("--from", dest="t0", type=float, default=15.0,
                    help="the hold: samples from this time on, s (default 15)")
    ap.add_argument("--columns", default=DEFAULT_COLUMNS)
    args = ap.parse_args(argv)
    p = load_params(args.params)
    log = read_log(args.log, p, columns=parse_columns(args.columns))
    k = log.t >= args.t0
    theta, psi = (float(np.mean(log.y[k, i])) for i in range(2))
    vp, vy = (float(np.mean(log.u[k, i])) for i in range(2))
    print(f"rig hold from {args.t0:g} s: pitch {math.degrees(theta):.2f} deg, yaw "
          f"{math.degrees(psi):.2f} deg, Vp {vp:.3f} V, Vy {vy:.3f} V")
    t = torques(p, theta, vp, vy)
    print(f"{args.params}: steady rotors {t['wp']:.0f} / {t['wy']:.0f} rad/s")
    for key, what in (("main", "main thrust x arm"), ("tail", "tail motor's reaction"),
                      ("gravity", "gravity"), ("pitch_net", "pitch net")):
        print(f"  {what:24s} {t[key] * 1e3:+8.2f} mN m")
    print(f"  {'pitch Coulomb friction':24s} +-{p.coulomb_pitch * 1e3:6.2f} mN m")
    print(f"  {'yaw net':24s} {t['yaw_net'] * 1e3:+8.2f} mN m (Coulomb +-"
          f"{p.coulomb_yaw * 1e3:.2f})")
    if t["main"] > 0:
        need = (-t["gravity"] - t["tail"]) / t["main"]
        lo = (-t["gravity"] - t["tail"] - p.coulomb_pitch) / t["main"]
        hi = (-t["gravity"] - t["tail"] + p.coulomb_pitch) / t["main"]
        print(f"  forward main thrust that balances pitch: x {need:.3f} ({lo:.2f}-{hi:.2f} "
              "within the pitch Coulomb friction)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
