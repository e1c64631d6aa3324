"""Measure the MAVLink rig path: lockstep speed and exactness, loss tolerance, flood,
free-running jitter and the rig watchdog.

Usage::

    python tools/mavlink_check.py speed [--duration 25] [--repeats 5] [--controller LAW]
                                        [--load] [--spin adaptive|always|never ...]
    python tools/mavlink_check.py cpu [--duration 8] [--repeats 3] [--tree PATH ...]
                                      [--spin adaptive|always|never ...] [--load]
                                      [--pin none|split|same ...]
    python tools/mavlink_check.py parts [--duration 3] [--repeats 3] [--tree PATH ...]
    python tools/mavlink_check.py opcodes [--steps 400] [--repeats 3] [--tree PATH ...]
    python tools/mavlink_check.py instructions [--steps 400] [--tree PATH ...]
    python tools/mavlink_check.py bound [--repeats 7]
    python tools/mavlink_check.py lockstep [--duration 25]
    python tools/mavlink_check.py loss [--duration 5] [--drop 0.05]
    python tools/mavlink_check.py flood [--duration 5] [--rate 50000] [--realtime]
                                        [--sockets N] [--unsigned]
                                        [--frames-per-datagram N]
    python tools/mavlink_check.py jitter [--rate 500] [--duration 5]
    python tools/mavlink_check.py watchdog [--trials 5] [--load] [--rt-priority N]

Every figure goes through the commands a user runs: ``heli2dof rig`` in its own process
(port 0) and ``heli2dof simulate --rig ...`` in another, reading ``--summary`` and
``rig --stats``.

- ``speed``: lockstep steps/s of ``simulate --rig`` against ``rig --lockstep``, each run
  next to a plain pymavlink ping-pong measured just before it (HIL_ACTUATOR_CONTROLS ->
  HIL_STATE_QUATERNION between two processes on loopback, the same codec), ``--repeats``
  times: the median, min and max of each and of their ratio, the load before each run, and
  ``simulate`` on ``sim:``; with ``--spin``, each wait policy's run after the same
  ping-pong, interleaved;
- ``cpu``: per lockstep step, each process's CPU, its wait for a CPU and its context
  switches (``/proc/PID/task/*/schedstat`` and ``status``, sampled every 5 ms; the stepping
  phase is where the rig, idle before the arm and after the run, uses CPU), the share of
  samples with both on one core (``same_core``), and the steps/s; per ``--tree``,
  ``--spin`` policy and ``--pin`` (each side held to a core, or not), interleaved (A/B on
  one machine state). On a shared VM the CPU per step still moves with the load (up to 4x
  here): compare variants of one run;
- ``parts``: the lockstep step's work split by side, load-robust: ``simulate --rig``
  against a rig served in the same process and thread (the rig's turn runs inside the
  host's send, so nobody waits on a socket or a scheduler), over real loopback sockets;
  the median and 25th percentile per call of the host's ``read`` and ``write`` (the rig's
  turn taken out), the rig's turn (poll, handle: step and answer, housekeeping) and the
  whole step, per tree, interleaved;
- ``opcodes``: the same in-process run, its Python bytecode instructions per step counted
  (``sys.settrace`` with ``f_trace_opcodes``) over ``--steps`` steps after 200, by side
  (host, rig) and by function: deterministic whatever the load (up to the 1 Hz messages
  and the wall-clock housekeeping), but blind to C work (struct, numpy, MuJoCo, system
  calls); the minimum over ``--repeats`` per tree, interleaved;
- ``instructions``: the same in-process step with the raw host (no law, no log), its
  machine instructions per step counted by valgrind's callgrind (``--steps`` after 300),
  per tree: nothing of the load moves it (the wait's path is fixed), but the kernel's
  part of the system calls is not in it;
- ``bound``: what bounds ``speed``'s ratio: the thread CPU of a round trip of its
  pymavlink ping-pong and of a lockstep step (both ends in one thread, real loopback
  sockets), of the ``sim:`` closed loop, each the minimum of ``--repeats`` batches, the
  ping-pong's wall rate in the same minutes, and the best ratio the lockstep step's CPU
  allows: with no waiting at all, and with the ping-pong's waiting (docs/mavlink.md);
- ``lockstep``: max |state difference| of lockstep (with and without the float64
  supplement) against ``sim:``;
- ``loss``: lockstep through a relay losing ``--drop`` of the datagrams each way;
- ``flood``: a lockstep (or ``--realtime``) run, signed unless ``--unsigned``, while
  ``--sockets`` other local sockets send frames at ``--rate`` per second in all;
- ``jitter``: a free-running rig's period jitter under a PID loop;
- ``watchdog``: the age of the last command when the rig watchdog zeroed the motors after
  a cut link (the 50 ms figure): p50, p99 and max over the trials, with ``--load`` two busy
  loops beside them.

Each writes one JSON document to stdout. On a shared or loaded machine the absolute
figures move; the ratios to the baselines measured in the same run are what to compare.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

if importlib.util.find_spec("twin") is None:  # a clone without `pip install .`: its root
    sys.path.insert(0, os.fspath(Path(__file__).resolve().parent.parent))

from twin.hal.loopback import (
    HELI2DOF,
    LinkFaults,
    UdpRelay,
    flood_in_process,
    serve_in_process,
)

_ECHO = textwrap.dedent("""
    import socket, sys
    from pymavlink.dialects.v20 import common as m
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    print(s.getsockname()[1], flush=True)
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    while True:
        data, addr = s.recvfrom(65535)
        if data == b"stop":
            break
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                reply = mav.hil_state_quaternion_encode(
                    msg.time_usec, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                    0, 0, 0)
                s.sendto(reply.pack(mav), addr)
""")


def ping_pong(n: int) -> dict[str, float]:
    """Round trips/s of a bare pymavlink ping-pong between two processes on loopback."""
    from pymavlink.dialects.v20 import common as m

    proc = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(proc.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        mav = m.MAVLink(None, srcSystem=255, srcComponent=190)
        controls = [0.0] * 16
        for _ in range(2):  # warm-up, then measured
            t0 = time.perf_counter()
            for k in range(n):
                s.send(mav.hil_actuator_controls_encode(k, controls, 128, 1).pack(mav))
                while True:
                    msgs = mav.parse_buffer(s.recv(65535)) or []
                    if any(x.get_type() == "HIL_STATE_QUATERNION" for x in msgs):
                        break
            wall = time.perf_counter() - t0
        s.send(b"stop")
        s.close()
    finally:
        proc.wait(timeout=10)
    return {"round_trips": n, "wall_s": wall, "round_trips_per_s": n / wall}


def simulate(uri: str, duration: float, *extra: str) -> dict[str, Any]:
    """``heli2dof simulate --rig URI`` in its own process; returns its summary JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        out = subprocess.run([sys.executable, "-c", HELI2DOF, "simulate", "--rig", uri,
                              "--duration", str(duration), "--no-rrd", "--quiet",
                              "--summary", str(summary), *extra],
                             capture_output=True, text=True, timeout=600 + 10 * duration)
        if not summary.exists():
            raise SystemExit(f"simulate failed ({out.returncode}): {out.stderr}")
        doc = json.loads(summary.read_text())
    doc["exit_status"] = out.returncode
    return doc


def _steps_per_s(s: dict[str, Any]) -> float:
    return s["steps"] / s["wall_s"]


def _spread(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def _busy_loops(n: int) -> list[subprocess.Popen]:
    """``n`` processes that spin forever (one per core of a 2-core machine: load 2)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _stop(procs: list[subprocess.Popen]) -> None:
    for b in procs:
        b.kill()
        b.wait()


def _lockstep_run(duration: float, controller: str, site: str | None, spin: str | None
                  ) -> dict[str, Any]:
    """One ``simulate --rig`` run against ``rig --lockstep``, both under the wait policy
    ``spin`` (``site``: the folder of :data:`_SPIN_POLICY`; None: the tree's default)."""
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "H2D_CHECK_SPIN")}
    if spin is not None:
        os.environ["H2D_CHECK_SPIN"] = spin
        os.environ["PYTHONPATH"] = os.pathsep.join(
            x for x in (site, saved["PYTHONPATH"]) if x)
    try:
        with serve_in_process("--lockstep") as rig:
            return simulate(rig.uri, duration, "--controller", controller)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _speed_figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    return {k: _spread([r[k] for r in runs]) for k in (
        "lockstep_steps_per_s", "ping_pong_round_trips_per_s", "lockstep_over_ping_pong",
        "load_average_1min")}


def speed(duration: float, repeats: int = 5, controller: str = "annibocc",
          load: bool = False, spins: list[str] | None = None) -> dict[str, Any]:
    """Lockstep steps/s against the ping-pong measured just before it, ``repeats`` times
    (median, min and max of each and of their ratio), plus ``sim:`` once; the load average
    before each run and what the build has (numba: the ``fast`` extra). With ``load``, two
    busy loops run beside every measurement (the ping-pong's too). ``spins``: wait policies
    (as ``cpu --spin``), each run after the same ping-pong, interleaved; the figures of
    each under ``variants`` (the top-level ones are the first policy's)."""
    from controllers import _annibocc_kernel

    names = spins or [None]
    per: dict[str, list[dict[str, Any]]] = {str(n): [] for n in names}
    busy = _busy_loops(2 if load else 0)
    try:
        with tempfile.TemporaryDirectory() as site:
            (Path(site) / "sitecustomize.py").write_text(_SPIN_POLICY)
            for _ in range(repeats):
                load_avg = os.getloadavg()[0]
                pp = ping_pong(5000)["round_trips_per_s"]
                for n in names:
                    mav = _lockstep_run(duration, controller, site, n)
                    lock = _steps_per_s(mav)
                    per[str(n)].append({
                        "lockstep_steps_per_s": lock, "ping_pong_round_trips_per_s": pp,
                        "lockstep_over_ping_pong": lock / pp, "load_average_1min": load_avg,
                        "outcome": mav["outcome"],
                        "rtt_p50_ms": (mav.get("link") or {}).get("rtt_p50_ms")})
        sim = simulate("sim:", duration, "--controller", controller)
    finally:
        _stop(busy)
    runs = per[str(names[0])]
    out = {"duration_s": duration, "controller": controller, "repeats": repeats,
           "busy_loops": len(busy), **_speed_figures(runs),
           "sim_steps_per_s": _steps_per_s(sim),
           "build": {"numba": bool(_annibocc_kernel.AVAILABLE),
                     "python": sys.version.split()[0], "cpus": os.cpu_count()},
           "runs": runs}
    if spins:
        out["variants"] = {n: {**_speed_figures(r), "runs": r} for n, r in per.items()}
    return out


_SERVING_PORT = re.compile(r"serving the .* twin on \S+:(\d+)")


#: ``cpu``: a ``sitecustomize`` that sets the lockstep wait's policy before the host or the
#: rig opens a connection, from ``H2D_CHECK_SPIN``: in a tree with
#: ``profile.LOCKSTEP_SPIN_POLICY`` it sets that (``adaptive``, ``always``, ``never``); in an
#: older one (this tree's modules before it, or the single-module layout) ``never`` sets
#: ``LOCKSTEP_SPIN_S`` = 0 (both wait in ``select``) and ``always`` turns the spinning poll's
#: preemption check off; ``adaptive`` changes nothing there
_SPIN_POLICY = textwrap.dedent("""
    import importlib, os
    mode = os.environ.get("H2D_CHECK_SPIN", "adaptive")
    for name in ("twin.hal.mavlink.profile", "twin.hal.mavlink_profile"):
        try:
            p = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(p, "LOCKSTEP_SPIN_POLICY"):
            p.LOCKSTEP_SPIN_POLICY = mode
            mode = "set"
        elif mode == "never":
            p.LOCKSTEP_SPIN_S = 0.0
        break
    for name in ("twin.hal.mavlink.link", "twin.hal.mavlink_link"):
        try:
            link = importlib.import_module(name)
        except ImportError:
            continue
        if mode == "always":
            link.SPIN_PREEMPTIONS = 1 << 30
        break
""")


def _task_times(pid: int) -> tuple[float, float, int, int]:
    """(run s, runnable-but-waiting s, voluntary and involuntary context switches) of all
    threads of ``pid`` (Linux ``/proc``; zeros once it ended)."""
    run = wait = vol = invol = 0
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                r, w, _ = f.read().split()
            run += int(r)
            wait += int(w)
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                for line in f:
                    if line.startswith("voluntary_ctxt_switches"):
                        vol += int(line.split()[1])
                    elif line.startswith("nonvoluntary_ctxt_switches"):
                        invol += int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, ValueError):
        pass
    return run * 1e-9, wait * 1e-9, vol, invol


def _last_cpu(pid: int) -> int:
    """The core the main thread of ``pid`` last ran on (``/proc/PID/stat`` field 39;
    -1 once it ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[36])
    except (FileNotFoundError, ProcessLookupError, ValueError, IndexError):
        return -1


#: ``cpu --pin``: the cores each side is held to (``os.sched_setaffinity``) from its start
PINS = {"none": (None, None), "split": ({0}, {1}), "same": ({0}, {0})}


def _pinned(cores: set[int] | None):
    """A ``preexec_fn`` holding the child to ``cores`` (None: no function)."""
    if cores is None or not hasattr(os, "sched_setaffinity"):
        return None
    return lambda: os.sched_setaffinity(0, cores)


def _tree_root(tree: str | None) -> str:
    """The folder a ``--tree`` run imports ``twin`` from: its PYTHONPATH *and* its working
    directory (``python -c`` puts the working directory first on ``sys.path``: with the
    PYTHONPATH alone, as until 2026-12-21, a run started from a clone's root measured
    that clone whatever ``--tree`` said)."""
    return os.fspath(Path(tree or ".").resolve())


def _cpu_once(tree: str | None, duration: float, controller: str, site: str,
              spin: str = "adaptive", pin: str = "none") -> dict[str, Any]:
    """One lockstep run of ``duration`` s. Both processes' threads are sampled every 5 ms
    (``/proc/PID/task/*/schedstat``); the stepping phase is where the rig, idle before the
    arm and after the run, uses its CPU (from 5 % to 95 % of its CPU beyond its idle rate,
    measured for 0.5 s before the host starts: 90 % of the steps). Returns the steps, the
    host's wall, the phase's steps/s, and each side's CPU, wait for a CPU and context
    switches per step within that phase, and ``same_core``: the share of the phase's
    samples in which both main threads last ran on one core. ``site``: a folder holding
    :data:`_SPIN_POLICY` as ``sitecustomize.py``, applying ``spin``; ``pin``: a key of
    :data:`PINS` (the rig's and the host's cores)."""
    root = _tree_root(tree)
    rig_cores, host_cores = PINS[pin]
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "H2D_CHECK_SPIN": spin,
           "PYTHONPATH": os.pathsep.join((site, root))}
    rig = subprocess.Popen([sys.executable, "-c", HELI2DOF, "rig", "--listen",
                            "udpin:127.0.0.1:0", "--lockstep"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           env=env, cwd=root, preexec_fn=_pinned(rig_cores))
    samples: list[tuple[float, ...]] = []
    try:
        port = None
        while port is None:
            line = rig.stderr.readline()
            if not line:
                raise SystemExit("the rig did not start")
            m = _SERVING_PORT.search(line)
            port = int(m.group(1)) if m else None
        threading.Thread(target=lambda: rig.stderr.read(), daemon=True).start()
        t0, idle0 = time.monotonic(), _task_times(rig.pid)[0]
        time.sleep(0.5)   # the rig's idle CPU rate (select wake-ups), taken off below
        idle_rate = (_task_times(rig.pid)[0] - idle0) / (time.monotonic() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            summary = Path(tmp) / "summary.json"
            host = subprocess.Popen([sys.executable, "-c", HELI2DOF, "simulate", "--rig",
                                     f"udpout:127.0.0.1:{port}", "--duration", str(duration),
                                     "--no-rrd", "--quiet", "--summary", str(summary),
                                     "--controller", controller],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    env=env, cwd=root, preexec_fn=_pinned(host_cores))
            while host.poll() is None:
                samples.append((time.monotonic(), *_task_times(rig.pid),
                                *_task_times(host.pid),
                                float(_last_cpu(rig.pid) == _last_cpu(host.pid))))
                time.sleep(0.005)
            doc = json.loads(summary.read_text())
    finally:
        rig.terminate()
        rig.wait(20)
    a = np.array(samples)
    # the stepping phase: where the rig's CPU beyond its idle rate goes from 5 % to 95 % of
    # its total (the steps cost alike, so that span holds 90 % of them); on a loaded
    # machine the stepping rig may get less CPU a second than a threshold would catch
    excess = a[:, 1] - a[0, 1] - idle_rate * (a[:, 0] - a[0, 0])
    i = int(np.searchsorted(excess, 0.05 * excess[-1]))
    j = min(int(np.searchsorted(excess, 0.95 * excess[-1])), len(a) - 1)
    n = 0.9 * doc["steps"]
    phase = max(a[j, 0] - a[i, 0], 1e-9)
    out: dict[str, Any] = {"steps": doc["steps"], "wall_s": doc["wall_s"],
                           "outcome": doc["outcome"], "phase_s": phase,
                           "steps_per_s": n / phase}
    for side, c in (("rig", 1), ("host", 5)):
        d = a[j, c:c + 4] - a[i, c:c + 4]
        out[f"{side}_cpu_us"] = 1e6 * d[0] / n
        out[f"{side}_wait_us"] = 1e6 * d[1] / n
        out[f"{side}_vcsw"] = d[2] / n
        out[f"{side}_ivcsw"] = d[3] / n
    out["same_core"] = float(np.mean(a[i:j + 1, 9]))
    return out


def _variant(tree: str | None, spin: str, pin: str) -> str:
    """A ``cpu`` variant's key: ``"<tree> <spin>"``, with ``" pin=<pin>"`` when pinned."""
    return f"{tree} {spin}" + ("" if pin == "none" else f" pin={pin}")


def cpu(duration: float, repeats: int = 3, controller: str = "annibocc",
        trees: list[str] | None = None, spins: list[str] | None = None,
        load: bool = False, pins: list[str] | None = None) -> dict[str, Any]:
    """CPU per lockstep step of the host and of the rig process (:func:`_cpu_once`), for
    each tree in ``trees`` (None: this one) and each wait policy in ``spins`` (``adaptive``,
    this tree's; ``always`` spin, the contention check off; ``never``: both wait in
    ``select``, so the CPU is the step's work and its system calls), the variants' runs
    interleaved, ``repeats`` times: the median and spread of each figure, and the load.
    With ``load``, two busy loops run beside every run; ``pins``: keys of :data:`PINS`
    (each side held to its cores, or not: ``none``)."""
    variants = [(t, sp, pn) for t in (trees or [None]) for sp in (spins or ["adaptive"])
                for pn in (pins or ["none"])]
    per: dict[str, list[dict[str, Any]]] = {_variant(*v): [] for v in variants}
    loads = []
    busy = _busy_loops(2 if load else 0)
    try:
        with tempfile.TemporaryDirectory() as site:
            (Path(site) / "sitecustomize.py").write_text(_SPIN_POLICY)
            for _ in range(repeats):
                for t, sp, pn in variants:
                    loads.append(os.getloadavg()[0])
                    per[_variant(t, sp, pn)].append(
                        _cpu_once(t, duration, controller, site, sp, pn))
    finally:
        _stop(busy)
    out: dict[str, Any] = {"duration_s": duration, "controller": controller,
                           "repeats": repeats, "busy_loops": len(busy),
                           "load_average_1min": _spread(loads),
                           "python": sys.version.split()[0], "variants": {}}
    for v, rows in per.items():
        out["variants"][v] = {k: _spread([r[k] for r in rows]) for k in rows[0]
                              if k != "outcome"}
        out["variants"][v]["outcomes"] = sorted({r["outcome"] for r in rows})
    return out

def serve_inside_send(srv: Any, conn_cls: Any, side: list[str] | None = None) -> Any:
    """Serve ``srv``'s turn inside every host send (one thread: the host's write, then the
    rig's whole turn, then the host's read): the in-process harness of ``opcodes``, ``bound``,
    ``instructions`` and tests/test_mavlink_step_budget.py. ``side[0]`` names the side at
    work ("host" or "rig") for a profiler. Returns the undo (``conn_cls.send_raw`` back)."""
    send_raw = conn_cls.send_raw

    def send_then_serve(self, data, to=None):   # the rig's turn inside the host's send
        send_raw(self, data, to)
        if self is not srv.conn:
            if side is not None:
                side[0] = "rig"
            srv.handle(srv.conn.poll(0.0, 0.0, True), time.perf_counter())
            srv.housekeeping(time.perf_counter())
            if side is not None:
                side[0] = "host"

    conn_cls.send_raw = send_then_serve
    return lambda: setattr(conn_cls, "send_raw", send_raw)


#: :func:`serve_inside_send`'s source, for the scripts below that run in other trees
_SERVE_INSIDE_SEND = ("import time\nfrom typing import Any\n\n"
                      + textwrap.dedent(inspect.getsource(serve_inside_send)) + "\n")


#: ``parts``: ``simulate --rig`` with the rig served in the same thread, its turn inside
#: the host's send; this tree's layout or the older single-module one
_PARTS = textwrap.dedent("""
    import json, sys, time
    try:
        from twin.hal.mavlink.link import MavConnection
        from twin.hal.mavlink.host import MavlinkRig
        from twin.hal.mavlink import RigServer
    except ImportError:
        from twin.hal.mavlink_link import MavConnection
        from twin.hal.mavlink import MavlinkRig
        from twin.hal.server import RigServer
    from twin.cli.main import main
    clock = time.perf_counter
    srv = RigServer("udpin:127.0.0.1:0", "paper", lockstep=True)
    calls = {"read": [], "write": [], "rig": [], "step": []}
    last = [None]

    def rig_turn():
        t0 = clock()
        try:   # as the lockstep loop polls while a run steps (trees that have it)
            msgs = srv.conn.poll(0.0, 0.0, True)
        except TypeError:
            msgs = srv.conn.poll(0.0)
        if hasattr(srv, "handle"):
            srv.handle(msgs, t0)
            srv.housekeeping(clock())
        else:
            srv._on_closed(t0)
            for m, a in msgs:
                srv._handle(m, a, t0)
            srv._housekeeping(clock())
        calls["rig"].append(clock() - t0)

    send_raw = MavConnection.send_raw

    def send_then_serve(self, data, to=None):
        send_raw(self, data, to)
        if self is not srv.conn:
            rig_turn()

    MavConnection.send_raw = send_then_serve

    def timed(name):
        f = getattr(MavlinkRig, name)

        def g(self, *a):
            t0 = clock()
            n0 = len(calls["rig"])
            if name == "read":
                if last[0] is not None:
                    calls["step"].append(t0 - last[0])
                last[0] = t0
            try:
                return f(self, *a)
            finally:
                calls[name].append(clock() - t0 - sum(calls["rig"][n0:]))
        setattr(MavlinkRig, name, g)

    timed("read")
    timed("write")
    duration, law, summary = sys.argv[1:4]
    try:
        main(["simulate", "--rig", f"udpout:127.0.0.1:{srv.address[1]}", "--duration",
              duration, "--no-rrd", "--quiet", "--controller", law, "--summary", summary])
    except SystemExit:
        pass
    out = {}
    for k, v in calls.items():
        v = sorted(v[len(v) // 10:])   # the first tenth is the warm-up
        out[k] = {"median_us": 1e6 * v[len(v) // 2], "p25_us": 1e6 * v[len(v) // 4]}
    print(json.dumps(out))
""")


_OPCODES = textwrap.dedent("""
    import json, sys, time
    from collections import Counter
    import numpy as np
    from controllers import make_controller, make_reference
    from twin.hal import open_rig
    from twin.hal.mavlink import RigServer
    from twin.hal.mavlink.link import MavConnection
    from twin.hal.safety import SafeRig
    from twin.plant.params import load_params
    from twin.run.loop import run_closed_loop
    #: serve_inside_send
    side, counts = ["host"], Counter()

    def local(frame, event, arg):
        if event == "opcode":
            c = frame.f_code
            counts[(side[0], c.co_filename.rsplit("/", 1)[-1], c.co_name)] += 1
        return local

    def tracer(frame, event, arg):
        frame.f_trace_opcodes, frame.f_trace_lines = True, False
        return local

    def trace(on):   # the frames already running too
        sys.settrace(tracer if on else None)
        f = sys._getframe(1)
        while f is not None:
            f.f_trace, f.f_trace_opcodes = (local, True) if on else (None, False)
            f = f.f_back

    srv = RigServer("udpin:127.0.0.1:0", "paper", lockstep=True)
    serve_inside_send(srv, MavConnection, side)
    skip, n, law = 200, int(sys.argv[1]), sys.argv[2]
    k = [0]
    read = SafeRig.read

    def counted_read(self):
        if k[0] in (skip, skip + n):
            trace(k[0] == skip)
        k[0] += 1
        return read(self)

    SafeRig.read = counted_read
    p = load_params("paper")
    ctl = make_controller(law, p.model(), p.control_period, rng=np.random.default_rng(0))
    r = run_closed_loop(ctl, open_rig(f"udpout:127.0.0.1:{srv.address[1]}", params=p),
                        make_reference("paper"), (skip + n + 5) * p.control_period)
    trace(False)
    if r.stopped_early:
        raise SystemExit(r.stop_reason)
    by = Counter()
    for (s, _, _), v in counts.items():
        by[s] += v
    print(json.dumps({"host": by["host"] / n, "rig": by["rig"] / n,
                      "top": [[s, f"{f}:{fn}", v / n] for (s, f, fn), v
                              in counts.most_common(40)]}))
""").replace("#: serve_inside_send\n", _SERVE_INSIDE_SEND)


_BOUND = textwrap.dedent("""
    import json, socket, sys, time
    import numpy as np
    from pymavlink.dialects.v20 import common as m
    from controllers import make_controller, make_reference
    from twin.hal import open_rig
    from twin.hal.mavlink import RigServer
    from twin.hal.mavlink.link import MavConnection
    from twin.plant.params import load_params
    from twin.run.loop import run_closed_loop
    #: serve_inside_send
    tt, repeats = time.thread_time, int(sys.argv[1])
    e = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    e.bind(("127.0.0.1", 0))
    h = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    h.connect(e.getsockname())
    emav, hmav = m.MAVLink(None, 1, 1), m.MAVLink(None, 255, 190)
    controls = [0.0] * 16

    def round_trip(k):   # the ping-pong of `speed`, both ends in turn
        h.send(hmav.hil_actuator_controls_encode(k, controls, 128, 1).pack(hmav))
        data, addr = e.recvfrom(65535)
        for msg in emav.parse_buffer(data) or []:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                e.sendto(emav.hil_state_quaternion_encode(
                    msg.time_usec, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                    0, 0, 0).pack(emav), addr)
        assert any(x.get_type() == "HIL_STATE_QUATERNION"
                   for x in hmav.parse_buffer(h.recv(65535)) or [])

    pp = []
    for _ in range(repeats):
        t0 = tt()
        for k in range(2000):
            round_trip(k)
        pp.append((tt() - t0) / 2000)
    srv = RigServer("udpin:127.0.0.1:0", "paper", lockstep=True)
    serve_inside_send(srv, MavConnection)
    p = load_params("paper")

    def run(uri, d):
        ctl = make_controller("annibocc", p.model(), p.control_period,
                              rng=np.random.default_rng(0))
        t0 = tt()
        r = run_closed_loop(ctl, open_rig(uri, params=p), make_reference("paper"), d)
        if r.stopped_early:
            raise SystemExit(r.stop_reason)
        return (tt() - t0) / r.log.n

    uri = f"udpout:127.0.0.1:{srv.address[1]}"
    run(uri, 0.3), run("sim:", 0.3)
    ls = [run(uri, 1.0) for _ in range(repeats)]
    sim = [run("sim:", 1.0) for _ in range(repeats)]
    print(json.dumps({"ping_pong_cpu_us": 1e6 * min(pp), "lockstep_cpu_us": 1e6 * min(ls),
                      "sim_cpu_us": 1e6 * min(sim)}))
""").replace("#: serve_inside_send\n", _SERVE_INSIDE_SEND)


def bound(repeats: int = 7) -> dict[str, Any]:
    """What bounds ``speed``'s ratio (:data:`_BOUND`): the CPU a ping-pong round trip and a
    lockstep step cost, and the best ratio that CPU allows beside the ping-pong's wall rate
    measured in the same minutes."""
    load0 = os.getloadavg()[0]
    wall = ping_pong(5000)
    out = subprocess.run([sys.executable, "-c", _BOUND, str(repeats)], capture_output=True,
                         text=True, timeout=1800)
    lines = out.stdout.strip().splitlines()
    if out.returncode or not lines:
        raise SystemExit(f"bound failed ({out.returncode}): {out.stderr[-2000:]}")
    cpu = json.loads(lines[-1])
    t_pp = 1e6 / wall["round_trips_per_s"]
    waiting = max(t_pp - cpu["ping_pong_cpu_us"], 0.0)
    step = cpu["lockstep_cpu_us"]
    return {"repeats": repeats, "load_average_1min": [load0, os.getloadavg()[0]],
            "python": sys.version.split()[0], **cpu,
            "ping_pong_round_trips_per_s": wall["round_trips_per_s"],
            "ping_pong_wall_us": t_pp, "ping_pong_waiting_us": waiting,
            "lockstep_over_ping_pong_cpu": step / cpu["ping_pong_cpu_us"],
            "best_ratio_no_waiting": t_pp / step,
            "best_ratio_ping_pong_waiting": t_pp / (step + waiting),
            "step_cpu_for_0.8_no_waiting_us": t_pp / 0.8,
            "step_cpu_for_0.8_ping_pong_waiting_us": t_pp / 0.8 - waiting}


#: ``instructions``: the raw host (``MavlinkRig``, no law) and the served twin in one
#: thread, the rig's turn inside the host's send; the host's wait always spins, with a
#: window no run under valgrind outlasts (else its path would depend on valgrind's speed
#: and the machine's load: the adaptive policy counts runnable tasks, an expired spin
#: takes the kernel-timed read); ``argv[1]`` steps counted inside ``itertools.starmap``
#: (callgrind's ``--toggle-collect``) after 300
_INSTRUCTIONS = textwrap.dedent("""
    import itertools, sys, threading, time
    import numpy as np
    from twin.hal.mavlink import RigServer, profile
    from twin.hal.mavlink import host as host_module
    from twin.hal.mavlink.host import MavlinkRig
    from twin.hal.mavlink.link import MavConnection
    from twin.hal.mavlink.stepping import Lockstep
    from twin.plant.params import load_params
    #: serve_inside_send
    profile.LOCKSTEP_SPIN_POLICY = "always"
    host_module.LOCKSTEP_SPIN_S = 0.05
    srv = RigServer("udpin:127.0.0.1:0", "paper", lockstep=True)
    host = MavlinkRig(f"udpout:127.0.0.1:{srv.address[1]}", load_params("paper"))
    stop = threading.Event()   # open and arm against the served loop, then in one thread
    serving = threading.Thread(target=Lockstep(srv).run, args=(stop, time.perf_counter() + 600))
    serving.start()
    host.open(); host.arm(); host.read()
    stop.set(); serving.join()
    serve_inside_send(srv, MavConnection)
    u = np.array([0.5, -0.3])

    def step():
        host.write(u)
        host.read()

    for _ in range(300):
        step()
    list(itertools.starmap(step, itertools.repeat((), int(sys.argv[1]))))
""").replace("#: serve_inside_send\n", _SERVE_INSIDE_SEND)


def instructions(steps: int = 400, trees: list[str] | None = None) -> dict[str, Any]:
    """Machine instructions per lockstep step, host and rig together, counted by
    valgrind's callgrind (:data:`_INSTRUCTIONS`), per tree: load-proof, blind to the
    kernel's share of the system calls; a few minutes a tree under valgrind."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        raise SystemExit("instructions needs valgrind (apt-get install valgrind)")
    res: dict[str, Any] = {"steps": steps, "after_step": 300,
                           "python": sys.version.split()[0], "trees": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for t in trees or [None]:
            root = _tree_root(t)
            out = subprocess.run(
                [valgrind, "--tool=callgrind", "--collect-atstart=no",
                 "--toggle-collect=starmap_next", f"--callgrind-out-file={tmp}/cg.out",
                 sys.executable, "-c", _INSTRUCTIONS, str(steps)],
                capture_output=True, text=True, timeout=3600, cwd=root,
                env={**os.environ, "PYTHONPATH": root})
            m = re.search(r"Collected : ([\d,]+)", out.stderr)
            if out.returncode or m is None:
                raise SystemExit(f"instructions failed ({out.returncode}): "
                                 f"{out.stderr[-2000:]}")
            res["trees"][str(t)] = int(m.group(1).replace(",", "")) / steps
    return res


def opcodes(steps: int, repeats: int = 3, controller: str = "annibocc",
            trees: list[str] | None = None) -> dict[str, Any]:
    """Python bytecode instructions per lockstep step by side (:data:`_OPCODES`), per tree,
    the trees' runs interleaved, ``repeats`` times: the minimum and the median of each, and
    the first run's 40 costliest functions."""
    trees = trees or [None]
    per: dict[str, list[dict[str, Any]]] = {str(t): [] for t in trees}
    for _ in range(repeats):
        for t in trees:
            root = _tree_root(t)
            out = subprocess.run([sys.executable, "-c", _OPCODES, str(steps), controller],
                                 capture_output=True, text=True, timeout=1800, cwd=root,
                                 env={**os.environ, "PYTHONPATH": root})
            lines = out.stdout.strip().splitlines()
            if out.returncode or not lines:
                raise SystemExit(f"opcodes failed ({out.returncode}): {out.stderr[-2000:]}")
            per[str(t)].append(json.loads(lines[-1]))
    res: dict[str, Any] = {"steps": steps, "after_step": 200, "controller": controller,
                           "repeats": repeats, "python": sys.version.split()[0], "trees": {}}
    for t, rows in per.items():
        tot = [r["host"] + r["rig"] for r in rows]
        res["trees"][t] = {
            "total_min": min(tot), "total_median": float(np.median(tot)),
            "host_min": min(r["host"] for r in rows), "rig_min": min(r["rig"] for r in rows),
            "top": rows[0]["top"]}
    return res


def parts(duration: float, repeats: int = 3, controller: str = "annibocc",
          trees: list[str] | None = None) -> dict[str, Any]:
    """Per-call medians and 25th percentiles of the host's ``read``, ``write``, the rig's
    turn and the whole step (:data:`_PARTS`), per tree, the trees' runs interleaved,
    ``repeats`` times (the median of each figure over the repeats)."""
    trees = trees or [None]
    per: dict[str, list[dict[str, Any]]] = {str(t): [] for t in trees}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for t in trees:
                root = _tree_root(t)
                env = {**os.environ, "PYTHONPATH": root}
                loads.append(os.getloadavg()[0])
                out = subprocess.run([sys.executable, "-c", _PARTS, str(duration), controller,
                                      str(Path(tmp) / "s.json")], capture_output=True,
                                     text=True, env=env, timeout=600 + 10 * duration, cwd=root)
                lines = out.stdout.strip().splitlines()
                if out.returncode or not lines:
                    raise SystemExit(f"parts failed ({out.returncode}): {out.stderr[-2000:]}")
                per[str(t)].append(json.loads(lines[-1]))
    res: dict[str, Any] = {"duration_s": duration, "controller": controller,
                           "repeats": repeats, "load_average_1min": _spread(loads),
                           "python": sys.version.split()[0], "trees": {}}
    for t, rows in per.items():
        res["trees"][t] = {f"{part}_{q}": float(np.median([r[part][q] for r in rows]))
                           for part in rows[0] for q in ("median_us", "p25_us")}
    return res

def lockstep(duration: float) -> dict[str, Any]:
    """Max |difference| of the summaries, lockstep vs sim:, with and without H2D_X64."""
    ref = simulate("sim:", duration)
    out: dict[str, Any] = {"duration_s": duration, "steps": ref["steps"]}
    keys = ("rms_error_rad", "max_abs_error_rad", "max_abs_tau", "input_total_variation")
    for exact in (True, False):
        with serve_in_process("--lockstep", *(() if exact else ("--no-exact",))) as rig:
            run = simulate(rig.uri, duration)
        out["exact_supplement" if exact else "float32_only"] = {
            "outcome": run["outcome"],
            "max_abs_diff": {k: float(np.max(np.abs(np.subtract(run[k], ref[k]))))
                             for k in keys},
            "steps_per_s": _steps_per_s(run),
        }
    return out


def loss(duration: float, drop: float) -> dict[str, Any]:
    """Lockstep through ``drop`` loss each way: exactness, resends and the time it costs."""
    ref = simulate("sim:", duration)
    keys = ("rms_error_rad", "max_abs_error_rad", "max_abs_tau", "input_total_variation")
    with serve_in_process("--lockstep") as rig:
        f = LinkFaults(drop=drop)
        with UdpRelay(("127.0.0.1", rig.port), to_rig=f, to_host=f, seed=1) as relay:
            run = simulate(relay.uri, duration)
            counts = dict(relay.counts)
    return {"duration_s": duration, "drop_each_way": drop, "outcome": run["outcome"],
            "stop_reason": run["stop_reason"],
            "max_abs_summary_diff": max(float(np.max(np.abs(np.subtract(run[k], ref[k]))))
                                        for k in keys),
            "steps_per_s": _steps_per_s(run), "relay": counts, "link": run.get("link")}


def flood(duration: float, rate: float, realtime: bool = False, sockets: int = 1,
          signed: bool = True, frames_per_datagram: int = 1) -> dict[str, Any]:
    """A run (lockstep, or real time with a PID host on ``quanser-heli``), signed or not,
    while ``sockets`` other local sockets of another process flood the rig with frames at
    ``rate`` per second in all, ``frames_per_datagram`` in each datagram (the rate the
    flood achieved is measured and reported)."""
    with tempfile.TemporaryDirectory() as tmp:
        key = Path(tmp) / "rig.key"
        key.write_text(os.urandom(32).hex())
        key.chmod(0o600)
        stats = Path(tmp) / "stats.json"
        mode = () if realtime else ("--lockstep",)
        keyed = ("--signing-key-file", str(key)) if signed else ()
        params = ("--params", "quanser-heli") if realtime else ()
        with serve_in_process(*mode, *keyed, *params, "--stats", str(stats)) as rig:
            with flood_in_process(rig.port, rate, sockets=sockets,
                                  frames_per_datagram=frames_per_datagram) as fl:
                result = simulate(rig.uri, duration, *keyed,
                                  *(("--controller", "pid", "--params", "quanser-heli",
                                     "--max-missed", "1000000") if realtime else ()))
            rig.finish()
        report = json.loads(stats.read_text())
    return {"mode": "real-time" if realtime else "lockstep", "signed": signed,
            "duration_s": duration, "flood_rate_target": rate, "flood": fl.as_dict(),
            "outcome": result["outcome"],
            "stop_reason": result["stop_reason"], "steps_per_s": _steps_per_s(result),
            "samples_missed": result["samples_missed"],
            "watchdog_latched_steps": result["watchdog_latched_steps"],
            "rig_watchdog_trips": len(report["watchdog_trips"]),
            "rig_rejected_signature": report["rejected_signature"],
            "rig_rate_limited": report["rate_limited"],
            "rig_timing": report.get("timing"), "link": result.get("link"),
            "load_average": os.getloadavg()}


def jitter(rate: float, duration: float) -> dict[str, Any]:
    """Free-running rig timing at ``rate`` Hz under a closed PID loop of ``duration`` s."""
    from twin.plant.params import load_params

    plant = load_params("paper").replace(control_rate_hz=rate, name=f"paper-{rate:g}hz")
    with tempfile.TemporaryDirectory() as tmp:
        params, stats = Path(tmp) / "params.toml", Path(tmp) / "stats.json"
        plant.save(params)
        with serve_in_process("--params", str(params), "--stats", str(stats)) as rig:
            run = simulate(rig.uri, duration, "--params", str(params), "--controller", "pid",
                           "--max-missed", "1000000")
            rig.finish()
        report = json.loads(stats.read_text())
    return {"rate_hz": rate, "host_steps": run["steps"], "host_stop": run["stop_reason"],
            "link": run.get("link"), **report["timing"]}


def _cut_when_running(relay: UdpRelay, datagrams: int, done: threading.Event) -> None:
    """Cut ``relay`` once it has forwarded ``datagrams`` (about 1 s of a 1 kHz run, however
    long the host process took to start on a loaded machine)."""
    while not done.is_set() and relay.counts["forwarded"] < datagrams:
        time.sleep(0.01)
    relay.cut()


def watchdog(trials: int, load: bool = False, rt_priority: int | None = None
             ) -> dict[str, Any]:
    """Age of the last command when the rig watchdog zeroed the motors after a cut, over
    ``trials`` runs; with ``load``, two busy loops (one per core of a 2-core machine) run
    beside the rig and the host."""
    ages = []
    busy = _busy_loops(2 if load else 0)
    rt = ("--rt-priority", str(rt_priority)) if rt_priority is not None else ()
    thread = None
    try:
        for _ in range(trials):
            with tempfile.TemporaryDirectory() as tmp:
                stats = Path(tmp) / "stats.json"
                with serve_in_process("--stats", str(stats), *rt) as rig:
                    relay = UdpRelay(("127.0.0.1", rig.port))
                    done = threading.Event()
                    cutter = threading.Thread(target=_cut_when_running,
                                              args=(relay, 2000, done), daemon=True)
                    cutter.start()
                    simulate(relay.uri, 4.0, "--controller", "pid", "--max-missed", "1000000")
                    done.set()
                    cutter.join(5.0)
                    relay.close()
                    rig.finish()
                report = json.loads(stats.read_text())
                thread = report.get("watchdog_thread", thread)
                ages.extend(t["command_age_s"] for t in report["watchdog_trips"])
    finally:
        _stop(busy)
    a = np.array(ages)
    out: dict[str, Any] = {"trials": trials, "trips": len(ages), "limit_s": 0.05,
                           "busy_loops": len(busy), "watchdog_thread": thread,
                           "command_age_s": ages, "load_average": os.getloadavg()}
    if a.size:
        out.update(command_age_p50_s=float(np.percentile(a, 50)),
                   command_age_p99_s=float(np.percentile(a, 99)),
                   command_age_max_s=float(a.max()))
    return out


def main() -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("speed", "cpu", "parts", "opcodes", "instructions",
                                    "bound", "lockstep",
                                    "loss", "flood", "jitter", "watchdog"))
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--rate", type=float, default=None, metavar="HZ")
    p.add_argument("--drop", type=float, default=0.05, metavar="P")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--steps", type=int, default=400, help="opcodes, instructions: steps counted")
    p.add_argument("--repeats", type=int, default=5, help="speed: runs (median and spread)")
    p.add_argument("--controller", default="annibocc", help="speed, cpu, parts: the host's law")
    p.add_argument("--tree", action="append", default=None, metavar="PATH",
                   help="cpu, parts, opcodes, instructions: a source tree to measure (its "
                        "PYTHONPATH; repeatable, interleaved; default this one)")
    p.add_argument("--load", action="store_true",
                   help="speed, cpu, watchdog: two busy loops beside the rig and the host")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="watchdog: rig --rt-priority N")
    p.add_argument("--spin", action="append", default=None,
                   choices=("adaptive", "always", "never"),
                   help="cpu, speed: the lockstep wait (repeatable, interleaved; "
                        "twin/hal/mavlink/profile.py LOCKSTEP_SPIN_POLICY is the default): "
                        "adaptive spin, always spin (judged by hits only), never (poll: "
                        "the work alone)")
    p.add_argument("--pin", action="append", default=None, choices=tuple(PINS),
                   help="cpu: hold the rig and the host to cores 0 and 1 (split), both to "
                        "core 0 (same) or neither (none; repeatable, interleaved)")
    p.add_argument("--realtime", action="store_true", help="flood: a real-time rig")
    p.add_argument("--sockets", type=int, default=1, help="flood: flooding sockets")
    p.add_argument("--unsigned", action="store_true", help="flood: no signing key")
    p.add_argument("--frames-per-datagram", type=int, default=1, metavar="N",
                   help="flood: frames in each flooding datagram")
    a = p.parse_args()
    d = a.duration
    if a.what == "speed":
        res = speed(25.0 if d is None else d, a.repeats, a.controller, a.load, a.spin)
    elif a.what == "cpu":
        res = cpu(8.0 if d is None else d, 3 if a.repeats == 5 else a.repeats,
                  a.controller, a.tree, a.spin, a.load, a.pin)
    elif a.what == "parts":
        res = parts(3.0 if d is None else d, 3 if a.repeats == 5 else a.repeats,
                    a.controller, a.tree)
    elif a.what == "opcodes":
        res = opcodes(a.steps, 3 if a.repeats == 5 else a.repeats, a.controller, a.tree)
    elif a.what == "instructions":
        res = instructions(a.steps, a.tree)
    elif a.what == "bound":
        res = bound(7 if a.repeats == 5 else a.repeats)
    elif a.what == "lockstep":
        res = lockstep(25.0 if d is None else d)
    elif a.what == "loss":
        res = loss(5.0 if d is None else d, a.drop)
    elif a.what == "flood":
        res = flood(5.0 if d is None else d, 50_000.0 if a.rate is None else a.rate,
                    a.realtime, a.sockets, not a.unsigned, a.frames_per_datagram)
    elif a.what == "jitter":
        res = jitter(500.0 if a.rate is None else a.rate, 5.0 if d is None else d)
    else:
        res = watchdog(a.trials, a.load, a.rt_priority)
    sys.stdout.write(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
