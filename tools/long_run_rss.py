"""Peak memory (RSS) of a long ``heli2dof simulate`` run, sampled from outside the process.

Usage::

    python tools/long_run_rss.py --duration 3600            # the 1-hour real-time figure
    python tools/long_run_rss.py --duration 3600 --lockstep # the same run, not paced (minutes)
    python tools/long_run_rss.py --duration 300 --lockstep --extrapolate 3600
    python tools/long_run_rss.py --duration 60 -- --controller pid --no-rrd

It starts ``heli2dof simulate --realtime --duration D --quiet`` (``--lockstep``: without
``--realtime``, as fast as the host steps the twin; plus any arguments after ``--``; the
recording goes to a temporary folder unless they say otherwise; a real-time run is given
``--max-missed`` of 10 % of its steps, so that a loaded host measures memory rather than
stopping on missed samples), reads the process's ``VmRSS`` and ``VmHWM`` from
``/proc/PID/status`` every ``--every`` seconds, and writes one JSON document: the peak RSS,
the RSS at each sample, its growth over the middle half of the samples per minute of wall
time and per hour of run time (a bounded run grows by about nothing), the recording's size
and the run's summary (outcome, samples missed). ``--extrapolate S``: the RSS a run of S s
would reach at that growth (the RSS at the end of the middle half plus the growth per run
second times the seconds left), the fast check of a 1-hour figure. Linux only.

The run log streams (``twin.run.runlog.StreamingRunLog``: a few chunks of 4096 rows, whatever
the duration; it preallocated about 330 B a step, 1.2 GB an hour at 1 kHz, before): the
peak is what the process holds at start-up plus the recorder's buffers and rerun's
encoder. A measuring tool, not a test: a real-time run of an hour takes an hour.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HELI2DOF = "import sys; from twin.cli.main import main; sys.exit(main(sys.argv[1:]))"


def status_kib(pid: int) -> dict[str, int]:
    """``VmRSS`` and ``VmHWM`` (peak) of ``pid``, KiB."""
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(value.split()[0])
    return out


def measure(duration: float, extra: list[str], every: float, settle: float,
            lockstep: bool = False, extrapolate: float | None = None) -> dict:
    """Run and sample; returns the JSON document."""
    with tempfile.TemporaryDirectory() as tmp:
        args = ["simulate", *([] if lockstep else ["--realtime"]), "--duration", str(duration),
                "--quiet", *extra]
        if "--rrd" not in extra and "--no-rrd" not in extra:
            args += ["--rrd", str(Path(tmp) / "long.rrd")]
        if not lockstep and "--max-missed" not in extra:
            args += ["--max-missed", str(int(100 * duration))]   # 10 % of 1 kHz steps
        summary_path = Path(tmp) / "summary.json"
        if "--summary" not in extra:
            args += ["--summary", str(summary_path)]
        t0 = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-c", HELI2DOF, *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples: list[tuple[float, int]] = []
        peak = 0
        while proc.poll() is None:
            try:
                st = status_kib(proc.pid)
            except (OSError, ValueError):
                break
            samples.append((time.monotonic() - t0, st.get("VmRSS", 0)))
            peak = max(peak, st.get("VmHWM", 0))
            time.sleep(every)
        out, err = proc.communicate()
        rrd = Path(tmp) / "long.rrd"
        rrd_bytes = rrd.stat().st_size if rrd.exists() else None
        summary = None
        if summary_path.exists():
            full = json.loads(summary_path.read_text())
            summary = {k: full.get(k) for k in ("outcome", "steps", "duration_s",
                                                 "samples_missed", "max_missed", "wall_s")}
    # the slope over the run's middle: after start-up (imports, the preallocated run log,
    # at least --settle s) and before the end (the summary's temporaries, teardown)
    end = samples[-1][0] if samples else 0.0
    mid = [(t, r) for t, r in samples if max(settle, 0.25 * end) <= t <= 0.75 * end]
    growth = per_run_hour = projected = None
    wall = time.monotonic() - t0
    if len(mid) >= 3:
        t_min, r_mib = (np.array(x, dtype=float) for x in zip(*mid, strict=True))
        growth = float(np.polyfit(t_min / 60.0, r_mib / 1024.0, 1)[0])
        # run seconds per wall second (1 in real time; the twin's speed in lockstep)
        speed = duration / max(wall, 1e-9)
        per_run_hour = growth * 60.0 / speed
        if extrapolate is not None:
            at_mid_end = float(np.polyval(np.polyfit(t_min, r_mib / 1024.0, 1), t_min[-1]))
            left = max(0.0, extrapolate - speed * t_min[-1])
            projected = at_mid_end + per_run_hour * left / 3600.0
    return {"command": ["heli2dof", *args], "exit_status": proc.returncode,
            "duration_s": duration, "wall_s": wall, "lockstep": lockstep,
            "peak_rss_mib": peak / 1024,
            "rss_growth_mib_per_min_after_settle": growth,
            "rss_growth_mib_per_run_hour": per_run_hour,
            "extrapolated_to_s": extrapolate, "extrapolated_rss_mib": projected,
            "settle_s": settle, "summary": summary,
            "recording_bytes": rrd_bytes,
            "rss_mib": [(round(t, 1), round(r / 1024, 1)) for t, r in samples],
            "load_average": os.getloadavg(), "stderr_tail": err.strip().splitlines()[-3:]}


def main() -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=3600.0, metavar="S")
    p.add_argument("--every", type=float, default=1.0, metavar="S", help="sampling period")
    p.add_argument("--settle", type=float, default=30.0, metavar="S",
                   help="start-up time left out of the growth figure")
    p.add_argument("--lockstep", action="store_true",
                   help="run without --realtime (as fast as the host can)")
    p.add_argument("--extrapolate", type=float, default=None, metavar="S",
                   help="also give the RSS a run of S s would reach at the measured growth")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write here")
    p.add_argument("extra", nargs="*", help="more simulate arguments (after --)")
    a = p.parse_args()
    doc = json.dumps(measure(a.duration, a.extra, a.every, a.settle, a.lockstep,
                             a.extrapolate), indent=2) + "\n"
    sys.stdout.write(doc)
    if a.json is not None:
        a.json.write_text(doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
