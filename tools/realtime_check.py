"""Which real-time rates this machine holds: 1 kHz, 500 Hz and 250 Hz, with their jitter.

Usage::

    python tools/realtime_check.py [--rates 1000 500 250] [--duration 10] [--controller pid]
                                   [--params quanser-heli] [--load N] [--json PATH]

For each rate, a free-running served twin (``heli2dof rig`` in its own process, the preset
with ``control_rate_hz`` set to the rate and the physics timestep kept) is driven by the
closed loop of ``heli2dof simulate --rig udpout:...`` in this process (take-off from rest
included, no recording): the same path a lab's host runs against its rig. It reports, per
rate:

- the host loop's period (``RunLog.period_s``: wall time between two steps' compute):
  p50, p99 and max of ``|period - 1/rate|``;
- the samples the host missed (gaps in the rig's sequence numbers: the rig stepped on
  without a command from this host) and the default ``--max-missed`` budget simulate holds a
  real-time run to (:func:`twin.run.metrics.default_max_missed`);
- the rig's own serving loop (``rig --stats``): the same jitter figures and its overruns;
- the link's round trip p50/p99 (``MavlinkRig.link_quality``);
- ``holds``: the run completed its steps and missed no more samples than the budget: the
  rate a lab can pick and have ``simulate`` call the run ``completed``.

``--load N`` runs N busy loops beside rig and host (``while True: pass``), for the figures
under load. The load average (before and after), the CPU count and the versions are in the
output. One JSON document goes to stdout (and to ``--json``), then a Markdown table to
stderr. On a shared machine the figures move with what else runs: quote them with the load.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

if importlib.util.find_spec("twin") is None:  # a clone without `pip install .`: its root
    sys.path.insert(0, os.fspath(Path(__file__).resolve().parent.parent))

from controllers import controller_entry, make_reference  # noqa: E402
from twin.hal import open_rig  # noqa: E402
from twin.hal.loopback import serve_in_process  # noqa: E402
from twin.plant.params import HeliParams, load_params  # noqa: E402
from twin.run.loop import run_closed_loop  # noqa: E402
from twin.run.metrics import default_max_missed  # noqa: E402
from twin.run.takeoff import TakeOffPlanner  # noqa: E402
from twin.versions import versions  # noqa: E402

RATES_HZ = (1000.0, 500.0, 250.0)


def plant_at(base: HeliParams, rate: float) -> HeliParams:
    """``base`` run at ``rate`` Hz with its physics timestep kept (whole substeps)."""
    substeps = max(1, int(round(base.timestep ** -1 / rate)))
    return base.replace(control_rate_hz=float(rate), physics_substeps=substeps,
                        name=f"{base.name}-{rate:g}hz")


def jitter_figures(periods: np.ndarray, period: float) -> dict[str, float]:
    """p50/p99/max of ``|periods - period|`` (s) and the mean period."""
    p = np.asarray(periods, dtype=float)
    p = p[np.isfinite(p)]
    if p.size == 0:
        return {}
    err = np.abs(p - period)
    return {"mean_period_s": float(np.mean(p)), "jitter_p50_s": float(np.percentile(err, 50)),
            "jitter_p99_s": float(np.percentile(err, 99)), "jitter_max_s": float(np.max(err))}


def check_rate(base: HeliParams, rate: float, duration: float, controller: str
               ) -> dict[str, Any]:
    """One free-running run at ``rate`` Hz: host and rig timing, missed samples, verdict."""
    plant = plant_at(base, rate)
    with tempfile.TemporaryDirectory() as tmp:
        params_path, stats_path = Path(tmp) / "params.toml", Path(tmp) / "stats.json"
        plant.save(params_path)
        with serve_in_process("--params", str(params_path), "--stats", str(stats_path),
                              "--watchdog-ms", "2000") as served:
            ctl = controller_entry(controller).build(plant.model(), plant.control_period)
            rig = open_rig(served.uri, params=plant)
            result = run_closed_loop(ctl, rig, make_reference("paper"), duration,
                                     takeoff=TakeOffPlanner(), stop_on_missed=False)
            link = rig.link_quality()
            served.finish()
        rig_timing = json.loads(stats_path.read_text()).get("timing", {})
    lg = result.log
    n = lg.n
    missed = int(np.sum(np.maximum(np.diff(lg.seq[:n]) - 1, 0))) if n > 1 else 0
    budget = default_max_missed(n, True)
    host = jitter_figures(lg.period_s[1:n], plant.control_period)
    return {
        "rate_hz": rate, "period_s": plant.control_period, "steps": n,
        "stop_reason": result.stop_reason, "samples_missed": missed, "max_missed": budget,
        "host": host, "compute_p99_s": float(np.percentile(lg.compute_s[:n], 99)) if n else None,
        "rig": rig_timing,
        "round_trip_ms": {k: link.get(k) for k in ("rtt_p50_ms", "rtt_p99_ms", "rtt_max_ms")}
        if link else None,
        "holds": (not result.stopped_early) and missed <= budget,
    }


def table(report: dict[str, Any]) -> str:
    """The Markdown table of ``report`` (the docs quote it)."""
    ms = 1e3
    lines = ["| rate | holds | missed / budget | host jitter p50 / p99 / max [ms] | "
             "rig jitter p50 / p99 / max [ms] | rig overruns | round trip p50 / p99 [ms] |",
             "|---:|:---:|---:|---:|---:|---:|---:|"]
    for r in report["rates"]:
        h, g, rt = r["host"], r["rig"], r["round_trip_ms"] or {}

        def trio(d: dict[str, Any]) -> str:
            if "jitter_p50_s" not in d:
                return "n/a"
            return " / ".join(f"{ms * d[k]:.3f}" for k in ("jitter_p50_s", "jitter_p99_s",
                                                           "jitter_max_s"))

        rtt = " / ".join("n/a" if rt.get(k) is None else f"{rt[k]:.2f}"
                         for k in ("rtt_p50_ms", "rtt_p99_ms"))
        lines.append(f"| {r['rate_hz']:g} Hz | {'yes' if r['holds'] else 'no'} | "
                     f"{r['samples_missed']} / {r['max_missed']} | {trio(h)} | {trio(g)} | "
                     f"{g.get('overruns', 'n/a')} | {rtt} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", type=float, nargs="+", default=list(RATES_HZ), metavar="HZ")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="scenario seconds per rate (after the take-off)")
    p.add_argument("--controller", default="pid", help="the host's law (default pid)")
    p.add_argument("--params", default="quanser-heli", help="the rig's preset")
    p.add_argument("--load", type=int, default=0, metavar="N",
                   help="busy loops beside rig and host")
    p.add_argument("--json", type=Path, default=None, metavar="PATH")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    base = load_params(a.params)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(a.load)]
    try:
        load0 = os.getloadavg()
        t0 = time.time()
        rates = [check_rate(base, r, a.duration, a.controller) for r in a.rates]
        load1 = os.getloadavg()
    finally:
        for b in busy:
            b.terminate()
            b.wait()
    report = {
        "command": "python tools/realtime_check.py " + " ".join(argv or sys.argv[1:]),
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime(t0)),
        "params": a.params, "controller": a.controller, "duration_s": a.duration,
        "busy_loops": a.load, "load_average_before": list(load0),
        "load_average_after": list(load1), "cpus": os.cpu_count(),
        "platform": platform.platform(), "versions": versions(), "rates": rates,
    }
    text = json.dumps(report, indent=2)
    sys.stdout.write(text + "\n")
    if a.json is not None:
        a.json.write_text(text + "\n")
    sys.stderr.write(table(report) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
