"""Measure the MAVLink rig path: lockstep equivalence and free-running jitter.

Usage::

    python tools/mavlink_check.py lockstep [--duration 25]
    python tools/mavlink_check.py jitter [--rate 500] [--duration 5]

``lockstep`` runs the paper scenario on ``sim:`` and through ``MavlinkRig`` against a
lockstep ``RigServer`` on loopback (with and without the float64 supplement) and reports the
maximum state difference. ``jitter`` starts ``heli2dof rig`` free-running in its own process
at ``--rate`` Hz, closes a PID loop on it from this process for ``--duration`` s and reports
the rig's period jitter (p50/p99/max) and overruns. Both write one JSON document to stdout.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from controllers import make_controller, make_reference
from twin.hal import open_rig
from twin.hal.loopback import free_udp_port, serve_in_thread
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop


def _paper(uri: str, duration: float) -> Any:
    plant = load_params("paper")
    ctl = make_controller("annibocc", plant.model(), plant.control_period,
                          rng=np.random.default_rng(0))
    return run_closed_loop(ctl, open_rig(uri, params=plant), make_reference("paper"), duration)


def lockstep(duration: float) -> dict[str, Any]:
    """Max |state difference| MAVLink lockstep vs sim: over the paper scenario, rad."""
    ref = _paper("sim:", duration)
    out: dict[str, Any] = {"duration_s": duration, "steps": ref.steps}
    for exact in (True, False):
        with serve_in_thread("paper", lockstep=True, exact=exact) as server:
            run = _paper(f"udpout:127.0.0.1:{server.address[1]}", duration)
        n = min(run.log.n, ref.log.n)
        key = "exact_supplement" if exact else "float32_only"
        out[key] = {
            "completed": not run.stopped_early,
            "max_abs_state_diff": float(np.max(np.abs(run.log.state_measured[:n]
                                                      - ref.log.state_measured[:n]))),
            "max_abs_angle_diff_rad": float(np.max(np.abs(run.log.state_measured[:n, :2]
                                                          - ref.log.state_measured[:n, :2]))),
            "wall_s": run.wall_s,
        }
    out["sim_wall_s"] = ref.wall_s
    return out


def jitter(rate: float, duration: float) -> dict[str, Any]:
    """Free-running rig timing at ``rate`` Hz under a closed loop of ``duration`` s."""
    plant = load_params("paper").replace(control_rate_hz=rate, name=f"paper-{rate:g}hz")
    with tempfile.TemporaryDirectory() as tmp:
        params, stats = Path(tmp) / "params.toml", Path(tmp) / "stats.json"
        plant.save(params)
        port = free_udp_port()
        proc = subprocess.Popen([sys.executable, "-m", "twin.cli.main", "rig", "--listen",
                                 f"udpin:127.0.0.1:{port}", "--params", str(params),
                                 "--duration", str(duration + 3.0), "--stats", str(stats)],
                                stdout=subprocess.DEVNULL)
        rig = open_rig(f"udpout:127.0.0.1:{port}", params=str(params))
        rig.rig.connect_timeout = 10.0
        ctl = make_controller("pid", plant.model(), plant.control_period)
        result = run_closed_loop(ctl, rig, make_reference("paper"), duration)
        proc.wait(timeout=duration + 30)
        report = json.loads(stats.read_text())
    return {"rate_hz": rate, "host_steps": result.steps, "host_stop": result.stop_reason,
            **report["timing"]}


def main() -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("lockstep", "jitter"))
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--rate", type=float, default=500.0, metavar="HZ")
    a = p.parse_args()
    if a.what == "lockstep":
        res = lockstep(25.0 if a.duration is None else a.duration)
    else:
        res = jitter(a.rate, 5.0 if a.duration is None else a.duration)
    sys.stdout.write(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
