"""Attacks on the compiled single-rig loop's claim (twin.run.compiled): the safety layer's
settings changed during a run, callbacks that stop it, odd references and rigs, runs again
on the same objects, a thread beside. Each runs ``run_closed_loop(..., compiled=False)`` and
``compiled=True`` on fresh rigs and laws and compares the runs byte for byte (all but the
timing columns), as tests/test_compiled_loop.py does.

A change a callback makes lands at the same step on both paths only from ``progress``
(a chunk ends at each step it is called for); a sink's ``update`` is called once per chunk.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from controllers import make_controller, make_reference
from controllers.base import Reference
from twin.hal.safety import Envelope, SafeRig
from twin.hal.sim import SimRig
from twin.plant.params import PRESETS
from twin.run.loop import run_closed_loop, summarize
from twin.run.runlog import ROW_LAYOUT

pytest.importorskip("numba")

_COLS = [n for name, width in ROW_LAYOUT for n in [name] * max(width, 1)]
_TIMING = [i for i, n in enumerate(_COLS) if n in ("compute_s", "period_s")]
_KA = {"k_a": [0.1, 0.1]}


def _rig(preset: str = "paper", *, safe: bool = True, **kw):
    initial = kw.pop("initial", None)
    sim = SimRig(PRESETS[preset], backlash=kw.pop("backlash", True), initial_state=initial)
    return SafeRig(sim, **kw) if safe else sim


def _law(preset: str = "paper"):
    plant = PRESETS[preset]
    return make_controller("annibocc", plant.model(), plant.control_period,
                           rng=np.random.default_rng(0))


def _same(a, b) -> None:
    """Two runs' results, logs and summaries, byte for byte but the timing columns."""
    assert (a.steps, a.stopped_early, a.stop_reason) == (b.steps, b.stopped_early,
                                                          b.stop_reason)
    assert type(a.error) is type(b.error) and str(a.error) == str(b.error)
    _same_log(a.log, b.log)
    sa, sb = (summarize(r, np.array([0.1, 0.1])) for r in (a, b))
    sa.pop("wall_s"), sb.pop("wall_s")
    assert sa == sb


def _same_log(la, lb) -> None:
    """Two run logs, byte for byte but the timing columns (the final tau row too)."""
    assert la.n == lb.n
    ra, rb = la.rows[:la.n + 1].copy(), lb.rows[:lb.n + 1].copy()
    ra[:, _TIMING] = rb[:, _TIMING] = 0.0
    if ra.tobytes() != rb.tobytes():
        bad = np.argwhere(ra.view(np.int64) != rb.view(np.int64))
        k, c = bad[0]
        raise AssertionError(f"{len(bad)} values differ, first row {k} {_COLS[c]}: "
                             f"{ra[k, c]!r} {rb[k, c]!r}")
    assert la.seq[:la.n].tobytes() == lb.seq[:lb.n].tobytes()
    for name in la.flags:
        assert la.flags[name][:la.n].tobytes() == lb.flags[name][:lb.n].tobytes(), name
    for name in la.diagnostics:
        assert (la.diagnostics[name][:la.n].tobytes()
                == lb.diagnostics[name][:lb.n].tobytes()), name


def _both(make_progress, duration: float = 1.0, reference=None, preset: str = "paper",
          **kw):
    """The run on each path; ``make_progress(rig)``: the run's progress callback."""
    runs = []
    for compiled in (False, True):
        rig = _rig(preset, **dict(kw))
        progress = None if make_progress is None else make_progress(rig)
        runs.append(run_closed_loop(_law(preset), rig, reference or make_reference("paper"),
                                    duration, compiled=compiled, progress=progress, meta=_KA))
    a, b = runs
    assert a.compiled_steps == 0 and b.compiled_steps > 0
    _same(a, b)
    return a, b


def _at(step: int, action):
    """A progress callback that does ``action(rig)`` once, at ``step``."""
    def make(rig):
        def progress(k: int, n: int) -> None:
            if k == step:
                action(rig)
        return progress
    return make


def _set(name: str, value):
    return lambda rig: setattr(rig, name, value)


@pytest.mark.parametrize("watchdog_s", [0.05, 0.0015, 0.0005, None])
def test_the_watchdog_timeout_changed_during_the_run(watchdog_s) -> None:
    """0.05 s (under the 98 steps of a 0.1 s chunk) and 1.5 periods must not trip on a
    lockstep twin (before the fix the compiled path's layer, its last command's time left at
    the Python step before the chunk, tripped at once); half a period trips at the next
    step on both; None lets chunks run long."""
    a, b = _both(_at(300, _set("watchdog_s", watchdog_s)))
    latched = a.log.flags["watchdog"][:a.log.n]
    assert latched.any() == (watchdog_s == 0.0005)
    if latched.any():
        assert int(np.argmax(latched)) == 301


def test_a_cleared_watchdog_runs_compiled_again() -> None:
    def make(rig):
        def progress(k: int, n: int) -> None:
            if k == 300:
                rig.watchdog_s = 0.0005
            elif k == 400:
                rig.watchdog_s = 0.1
                rig.clear_watchdog()
        return progress
    a, b = _both(make)
    latched = a.log.flags["watchdog"][:a.log.n]
    assert latched[301:400].all() and not latched[402:].any()
    assert b.compiled_steps > 500


@pytest.mark.parametrize("what", ["envelope", "limits", "limits-inf"])
def test_the_layers_bounds_changed_during_the_run(what) -> None:
    """A narrower envelope (the rig is past it: a breach at the next step), a lower clamp
    (saturation from the next step), no clamp."""
    value = {"envelope": Envelope(pitch=(-1.0, 0.05)),
             "limits": np.array([1.0, 1.0]),
             "limits-inf": np.array([np.inf, np.inf])}[what]
    name = "envelope" if what == "envelope" else "voltage_limits"
    a, b = _both(_at(600, _set(name, value)), preset="quanser-heli")
    if what == "envelope":
        assert "EnvelopeBreach" in a.stop_reason and a.steps == 601
    elif what == "limits":
        assert a.log.flags["saturated"][602:a.log.n].all()


def _raise(exc):
    def action(rig):
        raise exc
    return action


def test_a_progress_interrupt_stops_at_the_same_step() -> None:
    a, b = _both(_at(420, _raise(KeyboardInterrupt())))
    assert a.stop_reason == "interrupted" and a.steps == 421


def test_a_disarm_from_progress_stops_at_the_same_step() -> None:
    a, b = _both(_at(500, lambda rig: rig.disarm()))
    assert "NotArmed" in a.stop_reason and a.steps == 501


def test_a_progress_error_leaves_both_rigs_alike() -> None:
    """An unexpected error propagates on both paths; the twins are left in the same state."""
    twins = []
    for compiled in (False, True):
        rig = _rig()
        progress = _at(430, _raise(RuntimeError("boom")))(rig)
        with pytest.raises(RuntimeError, match="boom"):
            run_closed_loop(_law(), rig, make_reference("paper"), 1.0, compiled=compiled,
                            progress=progress, meta=_KA)
        twins.append(rig.rig.twin)
    a, b = twins
    assert a.data.qpos.tobytes() == b.data.qpos.tobytes()
    assert a.data.qvel.tobytes() == b.data.qvel.tobytes() and a.data.time == b.data.time


def test_a_nan_reference_stops_at_the_same_step() -> None:
    base = make_reference("paper")

    def nan_after(t: float) -> Reference:
        r = base(t)
        if t < 0.6:
            return r
        y = r.y_d.copy()
        y[1] = math.nan
        return Reference(y, r.yd_dot, r.yd_ddot)

    a, b = _both(None, reference=nan_after)
    assert a.stopped_early and 590 < a.steps < 620


def test_a_huge_command_saturates_alike() -> None:
    """A reference rate of 1e6 rad/s on pitch: u_d far past the clamp, the flag each step."""
    base = make_reference("paper")

    def fast(t: float) -> Reference:
        r = base(t)
        v = r.yd_dot.copy()
        v[0] += 1e6 if t >= 0.3 else 0.0
        return Reference(r.y_d, v, r.yd_ddot)

    a, b = _both(None, reference=fast, preset="quanser-heli")
    assert a.log.flags["saturated"][301:a.log.n].all()


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
def test_a_takeoff_from_the_envelopes_edge(preset) -> None:
    """From rest with the pitch on the envelope's upper bound exactly (the test is <=: the
    first sample is inside), taking off to the scenario's start (quantised encoders on
    quanser-heli: the bound set to the first report)."""
    from twin.run.takeoff import TakeOffPlanner

    initial = np.array([0.3, 0.0, 0.0, 0.0])
    edge = SimRig(PRESETS[preset], initial_state=initial)
    edge.open()
    top = float(edge.read().state[0])
    edge.close()
    runs = [run_closed_loop(_law(preset), _rig(preset, initial=initial,
                                               envelope=Envelope(pitch=(-1.0, top))),
                            make_reference("paper"), 0.8, compiled=c, meta=_KA,
                            takeoff=TakeOffPlanner()) for c in (False, True)]
    _same(*runs)
    a, b = runs
    assert a.log.state_measured[0, 0] == top and a.takeoff_steps > 100
    assert b.compiled_steps > 0.9 * b.steps


def test_the_same_rig_and_law_run_twice_and_two_rigs_in_turn() -> None:
    """Runs on the same objects again (the law reset, the twin where the last run left it),
    and two rigs in turn, give the same runs on both paths."""
    runs = {}
    for compiled in (False, True):
        rigs, laws = [_rig(), _rig("quanser-heli")], [_law(), _law("quanser-heli")]
        runs[compiled] = [run_closed_loop(laws[i], rigs[i], make_reference("paper"), 0.6,
                                          compiled=compiled, meta=_KA)
                          for i in (0, 1, 0, 1, 0)]
    for a, b in zip(runs[False], runs[True], strict=True):
        _same(a, b)
    assert all(r.compiled_steps > 0 for r in runs[True])


def test_a_compiled_run_beside_a_python_loop_in_a_thread() -> None:
    """The compiled chunk releases the GIL (nogil) and calls mj_step on its own twin while
    another thread steps another twin through the binding: each run is its solo run."""
    solo = [run_closed_loop(_law(), _rig(), make_reference("paper"), 3.0, compiled=c,
                            meta=_KA) for c in (True, False)]
    out: dict[str, object] = {}

    def other() -> None:
        out["python"] = run_closed_loop(_law(), _rig(), make_reference("paper"), 3.0,
                                        compiled=False, meta=_KA)

    thread = threading.Thread(target=other)
    thread.start()
    out["compiled"] = run_closed_loop(_law(), _rig(), make_reference("paper"), 3.0,
                                      compiled=True, meta=_KA)
    thread.join()
    _same(solo[0], out["compiled"])
    _same(solo[1], out["python"])


def _cli_run(tmp_path, name: str, args: list[str], monkeypatch, compiled: bool):
    """``heli2dof simulate ARGS`` in this process, on the compiled path or (its
    ``compiled_loop`` made to decline) the Python loop: (summary, recording, ran compiled)."""
    import json

    from twin.cli.main import main
    from twin.recording.replay import load_recording
    from twin.run import compiled as compiled_mod

    real, built = compiled_mod.compiled_loop, []

    def spy(controller, rig):
        loop = real(controller, rig) if compiled else None
        built.append(loop)
        return loop

    monkeypatch.setattr(compiled_mod, "compiled_loop", spy)
    rrd, summary = tmp_path / f"{name}.rrd", tmp_path / f"{name}.json"
    code = main(["simulate", *args, "--rrd", str(rrd), "--summary", str(summary), "--quiet"])
    monkeypatch.setattr(compiled_mod, "compiled_loop", real)
    assert code == 0
    return json.loads(summary.read_text()), load_recording(rrd), built[-1] is not None


def _drop_wall(d: dict) -> dict:
    return {k: (_drop_wall(v) if isinstance(v, dict) else v) for k, v in d.items()
            if k != "wall_s"}


@pytest.mark.parametrize("args", [
    ["--params", "quanser-heli", "--duration", "1.2345"],
    ["--no-backlash", "--duration", "0.7777", "--reference", "step"],
])
def test_simulate_writes_the_same_summary_and_recording(tmp_path, monkeypatch, args) -> None:
    """``heli2dof simulate``: the --summary JSON (wall time and ``loop`` aside) and the .rrd's every
    signal but /timing, its metadata (but ``loop``: which path ran) and outcome (wall time
    aside), on both paths."""
    sa, ra, ca = _cli_run(tmp_path, "python", args, monkeypatch, compiled=False)
    sb, rb, cb = _cli_run(tmp_path, "compiled", args, monkeypatch, compiled=True)
    assert (ca, cb) == (False, True)
    assert (sa.pop("loop"), sb.pop("loop")) == ("python", "compiled")   # the summary says it
    assert _drop_wall(sa) == _drop_wall(sb)
    assert (ra.meta.pop("loop"), rb.meta.pop("loop")) == ("python", "compiled")
    assert ra.meta == rb.meta and _drop_wall(ra.outcome) == _drop_wall(rb.outcome)
    assert ra.steps.tobytes() == rb.steps.tobytes() and ra.time_s.tobytes() == rb.time_s.tobytes()
    assert list(ra.signals) == list(rb.signals)
    for name, values in ra.signals.items():
        if not name.startswith("/timing"):
            assert values.tobytes() == rb.signals[name].tobytes(), name


def test_sigterm_mid_run_leaves_a_prefix_of_the_whole_run(tmp_path, monkeypatch) -> None:
    """SIGTERM to ``heli2dof simulate`` on the compiled path (most likely inside a chunk, so
    that the stop signal's exception comes as the chunk's call returns): exit 143, the
    summary's ``interrupted`` (SIGTERM), and the .rrd it leaves, finished, is the first
    steps of the Python loop's run of that many steps, every signal but /timing."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    from twin.recording.replay import load_recording

    path, summary = tmp_path / "term.rrd", tmp_path / "term.json"
    cmd = [sys.executable, "-m", "twin.cli.main", "simulate", "--duration", "100", "--rrd",
           str(path), "--summary", str(summary), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.stat().st_size > 2_000_000:   # well into the run
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in err, out + err
    s = json.loads(summary.read_text())
    assert (s["stop_reason"], s["stop_signal"]) == ("interrupted", "SIGTERM")
    cut = load_recording(path)
    assert not cut.unfinished and cut.meta["loop"] == "compiled"
    assert cut.n == s["steps"] == cut.outcome["steps"] and 1000 < cut.n < 100_000
    np.testing.assert_array_equal(cut.steps, np.arange(cut.n))
    args = ["--duration", repr(cut.n / 1000)]
    _, whole, _ = _cli_run(tmp_path, "whole", args, monkeypatch, compiled=False)
    assert whole.n == cut.n
    for name, values in whole.signals.items():
        if not name.startswith("/timing"):
            assert values.tobytes() == cut.signals[name].tobytes(), name


def test_a_stop_signal_as_a_chunk_returns_leaves_the_run_consistent(monkeypatch) -> None:
    """A stop signal that comes during a chunk is raised as the chunk's call returns (its
    result lost: before the fix the twin's physics had the chunk's steps and its Python
    state, the rig, the layer and the log had not). The run stops 'interrupted' with the
    chunk's steps logged, its log, twin and rig those of the Python loop's run of as many
    steps."""
    from twin.run import _compiled_kernel as kern

    real, calls = kern.run_chunk, []

    def interrupted(*args):
        out = real(*args)
        if args[-5] > 0:   # count: not the warm-up call
            calls.append(out)
            if len(calls) == 5:
                raise KeyboardInterrupt
        return out

    monkeypatch.setattr(kern, "run_chunk", interrupted)
    cut_rig = _rig()
    cut = run_closed_loop(_law(), cut_rig, make_reference("paper"), 2.0, meta=_KA)
    monkeypatch.setattr(kern, "run_chunk", real)
    assert cut.stop_reason == "interrupted" and cut.compiled_steps == sum(
        done for _, done in calls)
    rig = _rig()
    whole = run_closed_loop(_law(), rig, make_reference("paper"), cut.steps / 1000,
                            compiled=False, meta=_KA)
    assert whole.steps == cut.steps
    _same_log(whole.log, cut.log)
    a, b = rig.rig.twin, cut_rig.rig.twin
    assert a.get_state().physics.tobytes() == b.get_state().physics.tobytes()
    assert repr(a.sample()) == repr(b.sample())
    assert rig.last_sent.tobytes() == cut_rig.last_sent.tobytes()
    assert (rig._t_last_write, rig.saturated) == (cut_rig._t_last_write, cut_rig.saturated)


def test_a_disarm_of_the_backend_from_progress() -> None:
    """The SimRig under the layer disarmed (the layer still armed): the next write fails on
    both paths at the same step."""
    a, b = _both(_at(500, lambda rig: rig.rig.disarm()))
    assert a.stopped_early and a.steps == 501


class _Noisy:
    """A reference that is not a function of ``t`` alone: the paper's, plus a draw of its
    own generator per call (the compiled path must call it once a step, in order)."""

    def __init__(self) -> None:
        self.base, self.rng = make_reference("paper"), np.random.default_rng(3)

    def __call__(self, t: float) -> Reference:
        r = self.base(t)
        return Reference(r.y_d + 1e-3 * self.rng.standard_normal(2), r.yd_dot, r.yd_ddot)


def test_a_reference_with_state_of_its_own_is_called_once_a_step() -> None:
    runs = [run_closed_loop(_law(), _rig(), _Noisy(), 1.0, compiled=c, meta=_KA)
            for c in (False, True)]
    assert runs[1].compiled_steps > 900
    _same(*runs)


def test_a_twin_set_to_another_state_before_the_run() -> None:
    """``set_state`` before the run (the rig's open resets the twin: both paths start from
    its initial state, whatever the twin held)."""
    donor = _rig()
    run_closed_loop(_law(), donor, make_reference("paper"), 0.4, meta=_KA)
    snapshot = donor.rig.twin.get_state()
    runs = []
    for compiled in (False, True):
        rig = _rig()
        rig.rig.twin.set_state(snapshot)
        runs.append(run_closed_loop(_law(), rig, make_reference("paper"), 0.5,
                                    compiled=compiled, meta=_KA))
    _same(*runs)


def test_two_compiled_runs_in_two_threads_at_once() -> None:
    """nogil chunks on two twins at the same time (MuJoCo's mj_step on separate data)."""
    solo = run_closed_loop(_law("quanser-heli"), _rig("quanser-heli"),
                           make_reference("paper"), 1.5, compiled=False, meta=_KA)
    out: list = [None, None]

    def run(i: int) -> None:
        out[i] = run_closed_loop(_law("quanser-heli"), _rig("quanser-heli"),
                                 make_reference("paper"), 1.5, meta=_KA)

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in out:
        assert r.compiled_steps > 1000
        _same(solo, r)


def test_a_mujoco_callback_installed_during_the_run(tmp_path) -> None:
    """A progress callback installs mjcb_control at step 300, which raises at its 50th call.
    Before the fix the chunks went on calling mj_step from compiled code, and the callback's
    error ended the process in MuJoCo's error handler ("Python exception raised", exit 1: no
    safe stop, no recording closed); now the Python loop takes over at the next chunk and
    the error propagates after the safe stop, as on the Python loop, at the same step. In a
    subprocess: a regression must not take pytest down."""
    import subprocess
    import sys

    script = tmp_path / "cb.py"
    script.write_text('''
import sys
import mujoco, numpy as np
from controllers import make_controller, make_reference
from twin.hal.safety import SafeRig
from twin.hal.sim import SimRig
from twin.plant.params import PRESETS
from twin.run.loop import run_closed_loop
p, calls, rigs = PRESETS["paper"], [0], []
def cb(m, d):
    calls[0] += 1
    if calls[0] == 50:
        raise RuntimeError("callback error")
def progress(k, n):
    if k == 300:
        mujoco.set_mjcb_control(cb)
for compiled in (False, True):
    calls[0] = 0
    mujoco.set_mjcb_control(None)
    rig = SafeRig(SimRig(p))
    law = make_controller("annibocc", p.model(), p.control_period, rng=np.random.default_rng(0))
    try:
        run_closed_loop(law, rig, make_reference("paper"), 1.0, progress=progress,
                        compiled=compiled)
    except RuntimeError as exc:
        rigs.append((str(exc), rig.rig.twin.sample()[0], rig.armed, rig.rig.armed))
mujoco.set_mjcb_control(None)
print(rigs)
assert len(rigs) == 2 and rigs[0] == rigs[1] and not rigs[0][2], rigs
''')
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_law_reset_during_the_run() -> None:
    """``reset()`` of the law from progress at step 500 (its weights and last command back
    to their start): the chunks after it run from the law's arrays as they are then."""
    runs = []
    for compiled in (False, True):
        law = _law()

        def progress(k: int, n: int, law=law) -> None:
            if k == 500:
                law.reset()

        runs.append(run_closed_loop(law, _rig(), make_reference("paper"), 1.0,
                                    compiled=compiled, progress=progress, meta=_KA))
    assert runs[1].compiled_steps == 900   # chunks of 9: a step of Python at each 1 %
    _same(*runs)


@pytest.mark.parametrize("duration", [0.001, 0.002, 0.0026, 0.2504])
def test_runs_of_a_few_steps(duration) -> None:
    runs = [run_closed_loop(_law(), _rig(), make_reference("paper"), duration,
                            compiled=c, meta=_KA) for c in (False, True)]
    assert runs[0].steps == max(1, round(duration / 1e-3))
    _same(*runs)


class _FailingSink:
    """A sink whose ``update`` raises once the run has ``at`` steps (the compiled path calls
    it once a chunk: it stops at that chunk's end)."""

    def __init__(self, at: int) -> None:
        self.at, self.finished = at, None

    def start(self, meta, runlog) -> None:
        pass

    def update(self, n: int) -> None:
        if n >= self.at:
            raise RuntimeError(f"sink failed at {n}")

    def finish(self, result) -> None:
        self.finished = result


def test_a_failing_sink_leaves_a_consistent_run() -> None:
    """The error propagates after the safe stop on both paths; the compiled run's log, twin
    and layer are the Python loop's run of as many steps (it stops at the chunk's end)."""
    sink, rig = _FailingSink(400), _rig()
    with pytest.raises(RuntimeError, match="sink failed"):
        run_closed_loop(_law(), rig, make_reference("paper"), 1.0, sink=sink, meta=_KA)
    cut = sink.finished
    assert cut is not None and not rig.armed and cut.steps >= 401
    other = _rig()
    whole = run_closed_loop(_law(), other, make_reference("paper"), cut.steps / 1000,
                            compiled=False, meta=_KA)
    _same_log(whole.log, cut.log)
    a, b = other.rig.twin, rig.rig.twin
    assert a.get_state().physics.tobytes() == b.get_state().physics.tobytes()
    assert repr(a.sample()) == repr(b.sample())


def test_a_paced_rig_runs_the_python_loop() -> None:
    """--realtime's pacer around the rig (or the backend): not the compiled path's rig."""
    from twin.run import compiled as compiled_mod
    from twin.run.pacing import WallClockPacer

    assert compiled_mod.compiled_loop(_law(), WallClockPacer(_rig())) is None
    assert compiled_mod.compiled_loop(_law(), SafeRig(WallClockPacer(SimRig(
        PRESETS["paper"])))) is None
