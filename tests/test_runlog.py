"""RunLog: one call stores a step (row, sequence number, flags, diagnostics); a signal of
the wrong shape is refused by name, never broadcast."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import ControlOutput, DiagnosticsLayout, PackedDiagnostics, Reference
from twin.hal.base import StateSample
from twin.run.runlog import RunLog


def _step(rng: np.random.Generator, k: int, **bad):
    x = rng.normal(size=(6, 4))
    parts = {"state": x[0], "true_state": x[1], "tau": x[2, :2], "y_d": x[2, 2:],
             "yd_dot": x[3, :2], "yd_ddot": x[3, 2:], "u_d": x[4, :2], "u_sent": x[4, 2:]}
    parts.update(bad)
    sample = StateSample(seq=10 + k, t=0.5 + k, state=parts["state"], tau=parts["tau"],
                         true_state=parts["true_state"], flags={"armed": k % 2 == 0})
    ref = Reference(parts["y_d"], parts["yd_dot"], parts["yd_ddot"])
    return parts, sample, ref


def test_put_step_stores_every_signal_in_its_view(rng):
    lg = RunLog(5)
    layout = DiagnosticsLayout((("z", 2), ("w", 0)))
    steps = []
    for k in range(4):
        parts, sample, ref = _step(rng, k)
        diag = PackedDiagnostics(layout, rng.normal(size=3))
        lg.put_step(k, 0.1 * k, sample, ref, ControlOutput(parts["u_d"], diag),
                    parts["u_sent"], 1e-5 * k, 1e-3 * k)
        steps.append((parts, diag))
        assert lg.n == k + 1
    for k, (p, diag) in enumerate(steps):
        assert lg.t[k] == 0.1 * k and lg.seq[k] == 10 + k
        assert lg.compute_s[k] == 1e-5 * k and lg.period_s[k] == 1e-3 * k
        np.testing.assert_array_equal(lg.state_measured[k], p["state"])
        np.testing.assert_array_equal(lg.state_true[k], p["true_state"])
        for name in ("y_d", "yd_dot", "yd_ddot", "u_d", "u_sent"):
            np.testing.assert_array_equal(getattr(lg, name)[k], p[name], err_msg=name)
        if k:   # the tau a sample reports was applied during the previous period
            np.testing.assert_array_equal(lg.tau[k - 1], p["tau"])
        assert lg.flags["armed"][k] == (k % 2 == 0)
        np.testing.assert_array_equal(lg.diagnostics["z"][k], diag["z"])
        assert lg.diagnostics["w"][k] == diag["w"]
    # dict diagnostics and a rig without true state
    parts, sample, ref = _step(rng, 4, true_state=None)
    lg.put_step(4, 0.4, sample, ref, ControlOutput(parts["u_d"], {"k": 3.0}), parts["u_sent"],
                0.0, 0.0)
    assert np.all(np.isnan(lg.state_true[4])) and lg.diagnostics["k"][4] == 3.0


@pytest.mark.parametrize(("name", "value"), [
    ("u_d", np.array(5.0)),               # a scalar is not broadcast to both channels
    ("u_d", np.ones((1, 2))),
    ("u_sent", [1.0, 2.0]),               # a list is not an array of the documented shape
    ("state", np.zeros(3)),
    ("tau", np.zeros(4)),
    ("y_d", np.array(["a", "b"])),
])
def test_a_signal_of_the_wrong_shape_is_refused_by_name(rng, name, value):
    lg = RunLog(3)
    parts, sample, ref = _step(rng, 0, **{name: value})
    with pytest.raises(ValueError, match=f"'{name}' must be a float array of shape"):
        lg.put_step(0, 0.0, sample, ref, ControlOutput(parts["u_d"]), parts["u_sent"], 0.0,
                    0.0)
    assert lg.n == 0 and np.all(np.isnan(lg.rows[0]))


def test_runlog_packs_rows_and_tau_is_the_next_samples_report() -> None:
    """RunLog signals are views of one row matrix; tau[k] is what sample k+1 reported."""
    from controllers import make_controller, make_reference
    from twin.hal.sim import SimRig
    from twin.plant.params import PRESETS
    from twin.run.loop import run_closed_loop
    from twin.run.runlog import ROW_LAYOUT, ROW_WIDTH, RunLog

    plant = PRESETS["paper"]
    rig = SimRig(plant)
    taus = []
    read = rig.read

    def spy():  # record what every sample reports as tau
        s = read()
        taus.append(s.tau.copy())
        return s

    rig.read = spy
    ctl = make_controller("annibocc", plant.model(), plant.control_period)
    res = run_closed_loop(ctl, rig, make_reference("paper"), 0.05)
    lg = res.log
    n = lg.n
    # taus: one per step plus the final read of the safe stop
    np.testing.assert_array_equal(lg.tau[:n], np.array(taus[1:n + 1]))
    nan_ok = {"tau", "rotor_speed"}    # tau: the next sample's; no rotor speed on paper
    col, finite = 0, []
    for name, width in ROW_LAYOUT:
        if name not in nan_ok:
            finite += list(range(col, col + max(width, 1)))
        col += max(width, 1)
    assert np.all(np.isfinite(lg.rows[:n, finite]))
    assert np.all(np.isnan(lg.rotor_speed[:n])) and not lg.rotor_speed_measured
    assert np.shares_memory(lg.t, lg.rows) and np.shares_memory(lg.tau, lg.rows)
    assert sum(max(w, 1) for _, w in ROW_LAYOUT) == ROW_WIDTH
    assert RunLog(3).u_d.shape == (3, 2) and RunLog(3).tau.shape == (3, 2)


def test_run_log_bytes_bounds_what_a_run_log_holds():
    from twin.run.runlog import run_log_bytes

    lg = RunLog(10_000)
    for name in ("saturated", "watchdog", "rig_watchdog", "rig_sensor_fault"):
        lg.flag(name)
    lg.put_diagnostics(0, {f"d{i}": 0.0 for i in range(17)})   # ANNIBOCC's 17
    held = (lg.rows.nbytes + lg.seq.nbytes + sum(a.nbytes for a in lg.flags.values())
            + sum(a.nbytes for a in lg.diagnostics.values()))
    assert held <= run_log_bytes(10_000) < 2 * held


# ---------------------------------------------------------------------- streaming (issue 24)
def _paper_run(duration, *, keep_log, sink=None, takeoff=None, plant="paper"):
    from controllers import make_controller, make_reference
    from twin.hal import open_rig
    from twin.plant.params import load_params
    from twin.run.loop import run_closed_loop
    from twin.run.scenario import run_metadata

    params = load_params(plant)
    controller = make_controller("annibocc", params.model(), params.control_period,
                                 rng=np.random.default_rng(0))
    reference = make_reference("paper")
    meta = run_metadata(controller=controller, plant=params, nominal=params,
                        reference=reference, duration=duration, rig_uri="sim:",
                        backlash=True, seed=0)
    rig = open_rig("sim:", params=params, backlash=True)
    return run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta,
                           keep_log=keep_log, takeoff=takeoff)


class _HeldChunks:
    """A sink that notes how many chunks the streaming log holds at every step."""

    def __init__(self):
        self.most = 0

    def start(self, meta, runlog):
        self.runlog = runlog

    def update(self, n):
        self.most = max(self.most, self.runlog.held_chunks)

    def finish(self, result):
        pass


def test_a_streamed_run_holds_a_few_chunks_and_sums_the_same_figures(monkeypatch):
    """keep_log=False: at most the current chunk and the one the sink has not released
    (none here: no reader), the summary equal to the kept run's (to rounding), the arrays
    refused by name; keep_log=True: the arrays equal a preallocated log's, across chunk
    boundaries (tau of a chunk's last row is reported by the next chunk's first sample)."""
    import twin.run.runlog as runlog_mod
    from twin.run.loop import summarize
    from twin.run.runlog import RunLogStreamed

    monkeypatch.setattr(runlog_mod, "CHUNK_ROWS", 256)
    sink = _HeldChunks()
    streamed = _paper_run(3.0, keep_log=False, sink=sink)
    kept = _paper_run(3.0, keep_log=True)
    assert streamed.steps == kept.steps == 3000 and sink.most <= 2
    k_a = np.asarray(kept.meta["k_a"])
    a, b = summarize(streamed, k_a), summarize(kept, k_a)
    for key, value in b.items():
        if key == "wall_s":
            continue
        if isinstance(value, (float, list)):
            np.testing.assert_allclose(a[key], value, rtol=1e-12, err_msg=key)
        else:
            assert a[key] == value, key
    with pytest.raises(RunLogStreamed, match="keep_log=True"):
        _ = streamed.log.state_true
    # the kept log, chunked, equals one block filled by the same run
    lg = kept.log
    n = lg.n
    whole = runlog_mod.RunLog(n)
    first, cur = lg._at
    pieces = [*lg._sealed, (first, cur, n - first)]
    assert len(pieces) == 12
    for first, block, rows in pieces:
        whole.rows[first:first + rows] = block.rows[:rows]
    whole.rows[n] = cur.rows[n - first]
    np.testing.assert_array_equal(lg.rows[:n + 1], whole.rows[:n + 1])
    assert len(lg._sealed) == 1   # assembled: one copy of the run, not two
    assert np.all(np.isfinite(lg.tau[:n - 1]))
    assert np.all(np.diff(lg.seq[:n]) == 1) and lg.view("u_d").shape == (n, 2)
    assert set(lg.diagnostics) and all(len(v) >= n for v in lg.diagnostics.values())


def test_a_streamed_log_keeps_a_chunk_until_its_reader_releases_it():
    from twin.run.runlog import RunLogStreamed, StreamingRunLog

    rng = np.random.default_rng(1)
    lg = StreamingRunLog(np.array([0.1, 0.1]), chunk_rows=4, keep=False)
    reader = lg.attach()
    for k in range(13):
        parts, sample, ref = _step(rng, k)
        lg.put_step(k, 0.1 * k, sample, ref, ControlOutput(parts["u_d"]), parts["u_sent"],
                    0.0, 0.0)
    assert lg.held_chunks == 4                     # rows 0-11 sealed, 12 current
    block, first, end = lg.window(5, 13)
    assert (first, end) == (4, 8) and block.seq[1] == 15
    lg.release(reader, 8)
    assert lg.held_chunks == 2
    with pytest.raises(RunLogStreamed):
        lg.window(3, 5)
    lg.detach(reader)
    assert lg.held_chunks == 1


def test_a_writer_faster_than_its_reader_waits_for_it(monkeypatch):
    """Backpressure: beyond MAX_UNREAD unread chunks the writer waits (bounded memory for a
    lockstep twin far above real time), at most READER_WAIT_S a chunk (a reader that stopped
    does not stop the run); a reader that keeps up costs no wait."""
    import time

    import twin.run.runlog as runlog_mod
    from twin.run.runlog import MAX_UNREAD, StreamingRunLog

    monkeypatch.setattr(runlog_mod, "READER_WAIT_S", 0.05)
    rng = np.random.default_rng(2)
    for keeps_up in (True, False):
        lg = StreamingRunLog(np.array([0.1, 0.1]), chunk_rows=2, keep=False)
        reader = lg.attach()
        waits, wait = [], lg._released.wait
        lg._released.wait = (lambda timeout, waits=waits, wait=wait:
                             waits.append(timeout) or wait(timeout))
        t0 = time.perf_counter()
        for k in range(2 * (MAX_UNREAD + 4)):
            parts, sample, ref = _step(rng, k)
            lg.put_step(k, 0.1 * k, sample, ref, ControlOutput(parts["u_d"]), parts["u_sent"],
                        0.0, 0.0)
            if keeps_up:
                lg.release(reader, lg.n - 1)
        waited = time.perf_counter() - t0
        if keeps_up:
            assert waits == [] and lg.held_chunks <= 2
        else:   # one timed-out wait per chunk beyond MAX_UNREAD
            assert len(waits) == 3 and waited >= 3 * 0.05 and lg.held_chunks == MAX_UNREAD + 4


def test_flags_of_any_names_and_order_land_in_their_arrays(rng):
    # Steps whose flag names are the first columns in order take the one-call store; new
    # names, another order, a subset and more flags than the packed columns all take the
    # per-name path: every value lands in its own flag's array either way.
    names = [f"f{i}" for i in range(10)]
    plans = [names[:3], names[:3], names[:3][::-1], names[:2], names[:3], names, names,
             names[:3], [names[5], names[0]]]
    lg = RunLog(len(plans))
    want: dict[str, list[bool]] = {n: [False] * len(plans) for n in names}
    for k, keys in enumerate(plans):
        parts, sample, ref = _step(rng, k)
        values = {n: bool(rng.integers(2)) for n in keys}
        sample.flags.clear()
        sample.flags.update(values)
        for n, v in values.items():
            want[n][k] = v
        lg.put_step(k, 0.0, sample, ref, ControlOutput(parts["u_d"]), parts["u_sent"], 0.0,
                    0.0)
    assert list(lg.flags) == names
    for n in names:
        assert lg.flags[n].tolist() == want[n], n


def test_a_float_reference_is_logged_as_its_arrays_would_be(rng):
    from controllers.base import FloatReference

    parts, sample, ref = _step(rng, 0)
    lg = RunLog(2)
    out = ControlOutput(parts["u_d"])
    lg.put_step(0, 0.0, sample, ref, out, parts["u_sent"], 0.0, 0.0)
    floats = (*ref.y_d.tolist(), *ref.yd_dot.tolist(), *ref.yd_ddot.tolist())
    lg.put_step(1, 0.0, sample, FloatReference(*floats), out, parts["u_sent"], 0.0, 0.0)
    assert lg.rows[0].tobytes() == lg.rows[1].tobytes()


def test_a_step_outside_the_log_is_refused(rng):
    parts, sample, ref = _step(rng, 0)
    lg = RunLog(2)
    for k in (2, -1):
        with pytest.raises(IndexError):
            lg.put_step(k, 0.0, sample, ref, ControlOutput(parts["u_d"]), parts["u_sent"],
                        0.0, 0.0)
    assert lg.n == 0 and np.all(np.isnan(lg.rows))


def _interrupt_at_line(j: int, armed: list[bool]):
    """A trace function that raises KeyboardInterrupt (what a stop signal raises) at the
    ``j``-th line run in twin/run/ code once ``armed[0]`` is set; ``fired`` says where.

    The line events of ``with`` statements are skipped: a trace function sees the line
    again when the block exits, before the context manager's exit call, where raising would
    leak the lock; a signal's handler runs at the interpreter's own checks (calls, loops),
    which fall inside the block or after that call, never between."""
    import linecache
    import sys

    import twin.run.runlog as runlog_mod

    folder = runlog_mod.__file__.rsplit("/", 1)[0]
    count, fired = [0], []

    def local(frame, event, arg):
        if (event == "line" and armed[0] and not fired and not linecache.getline(
                frame.f_code.co_filename, frame.f_lineno).lstrip().startswith("with ")):
            count[0] += 1
            if count[0] == j:
                fired.append((frame.f_code.co_name, frame.f_lineno))
                raise KeyboardInterrupt
        return local

    def glob(frame, event, arg):
        return local if frame.f_code.co_filename.startswith(folder) else None

    return glob, fired, sys.settrace


@pytest.mark.parametrize("keep", [False, True])
def test_a_stop_signal_on_any_line_of_a_chunk_roll_loses_and_double_counts_nothing(keep):
    """A stop signal raises KeyboardInterrupt between any two bytecodes of the main thread,
    so also inside the run log's chunk roll. Raised at every line the roll (and what it
    calls in twin/run/) runs in turn: the log still holds exactly the rows stored before,
    its figures count each of them once, and the final tau lands after the last one
    (issue 24: CI's SIGTERM run summed a chunk twice: 'steps' 8192 against 4096 rows)."""
    from twin.run.runlog import _TAU_COLS, RunFigures, StreamingRunLog

    how = {"period": 1e-3, "stopped_early": True, "stop_reason": "interrupted",
           "breached": False, "wall_s": 0.0}
    k_a, c, n = np.array([0.1, 0.1]), 4, 8            # the stop comes in step n's roll
    rng = np.random.default_rng(3)
    steps = [_step(rng, k) for k in range(n + 1)]
    ref_log = RunLog(n)
    for k, (parts, sample, ref) in enumerate(steps[:n]):
        ref_log.put_step(k, 0.1 * k, sample, ref, ControlOutput(parts["u_d"]),
                         parts["u_sent"], 0.0, 0.0)
    final = steps[n][1].tau       # the stop's last read reports the last period's tau
    ref_log.set_final_tau(final)
    expect = RunFigures(k_a)
    expect.add(ref_log, 0, n, 0)
    fired_at = set()
    for j in range(1, 10_000):
        lg = StreamingRunLog(k_a, chunk_rows=c, keep=keep)
        reader = lg.attach()
        armed = [False]
        tracer, fired, settrace = _interrupt_at_line(j, armed)
        settrace(tracer)
        try:
            for k, (parts, sample, ref) in enumerate(steps):
                armed[0] = k == n
                lg.put_step(k, 0.1 * k, sample, ref, ControlOutput(parts["u_d"]),
                            parts["u_sent"], 0.0, 0.0)
        except KeyboardInterrupt:
            pass
        finally:
            settrace(None)
        if not fired:
            break                                    # every line of the roll was tried
        where = f"stop at {fired[0]}"
        fired_at.add(fired[0][0])
        assert lg.n == n, where
        lg.set_final_tau(final)
        figs = lg.figures(k_a)
        assert figs.rows == n and figs.after.steps[0] == expect.after.steps[0] == n, where
        got, want = figs.after.summary(0, **how), expect.after.summary(0, **how)
        assert got.keys() == want.keys(), where
        for key, value in want.items():   # to rounding: block sums against one sum
            if isinstance(value, str | bool | None):
                assert got[key] == value, f"{where}: {key}"
            else:
                np.testing.assert_allclose(got[key], value, rtol=1e-12,
                                           err_msg=f"{where}: {key}")
        block, first = lg.gather(0, n)
        np.testing.assert_array_equal(block.rows[first:first + n], ref_log.rows[:n],
                                      err_msg=where)
        np.testing.assert_array_equal(block.seq[first:first + n], ref_log.seq[:n])
        if keep:
            np.testing.assert_array_equal(lg.rows[:n], ref_log.rows[:n], err_msg=where)
            np.testing.assert_array_equal(lg.rows[n, _TAU_COLS], final, err_msg=where)
        lg.detach(reader)
    assert {"_roll", "add"} <= fired_at, fired_at    # the figures' sum was interrupted too
