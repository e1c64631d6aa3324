"""The compiled single-rig loop (twin.run.compiled) is the Python loop's run, bit for bit.

Each scenario runs twice, ``run_closed_loop(..., compiled=False)`` (the Python loop) and
``compiled=True``, on fresh rigs and laws; the run logs' every float signal (all but the
timing columns), sequence numbers, flags and diagnostics must be byte-identical, and the
steps, stop reason, error and summary the same. Each scenario also checks that the compiled
path ran, and where it stopped: inside a chunk, not at the first steps.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controllers import make_controller, make_reference
from controllers.base import Reference
from twin.hal.safety import Envelope, SafeRig
from twin.hal.sim import SimRig
from twin.plant.params import PRESETS
from twin.run import compiled as compiled_mod
from twin.run.loop import run_closed_loop, summarize
from twin.run.runlog import ROW_LAYOUT
from twin.run.takeoff import TakeOffPlanner

pytest.importorskip("numba")

#: the run log's timing columns (compute_s, period_s): the only ones allowed to differ
_NAMES = [name for name, _ in ROW_LAYOUT]
_TIMING = [i for i, name in enumerate(
    n for name, width in ROW_LAYOUT for n in [name] * max(width, 1))
    if name in ("compute_s", "period_s")]


def _plant(preset: str):
    """A preset, or ``NAME/2``: that preset with two physics substeps a control step."""
    name, _, sub = preset.partition("/")
    plant = PRESETS[name]
    return dataclasses.replace(plant, physics_substeps=int(sub)) if sub else plant


def _rig(preset: str, *, backlash: bool = True, safe: bool = True, initial=None,
         envelope: Envelope | None = None, lock: str | None = None,
         **safe_kw) -> SimRig | SafeRig:
    sim = SimRig(_plant(preset), backlash=backlash, initial_state=initial, lock=lock)
    return SafeRig(sim, envelope=envelope, **safe_kw) if safe else sim


def _law(preset: str):
    plant = _plant(preset)
    return make_controller("annibocc", plant.model(), plant.control_period,
                           rng=np.random.default_rng(0))


def _run(compiled: bool, preset: str, reference, duration: float, **kw):
    takeoff = kw.pop("takeoff", None)
    rig = _rig(preset, **kw)
    result = run_closed_loop(_law(preset), rig, reference, duration, takeoff=takeoff,
                             compiled=compiled, meta={"k_a": [0.1, 0.1]})
    return result


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def _assert_same(a, b) -> None:
    """Everything of two runs but the timing columns and wall times, byte for byte."""
    assert (a.steps, a.stopped_early, a.stop_reason, a.takeoff_steps) == (
        b.steps, b.stopped_early, b.stop_reason, b.takeoff_steps)
    assert type(a.error) is type(b.error) and str(a.error) == str(b.error)
    la, lb = a.log, b.log
    assert la.n == lb.n
    rows_a, rows_b = la.rows[:la.n + 1].copy(), lb.rows[:lb.n + 1].copy()
    rows_a[:, _TIMING] = rows_b[:, _TIMING] = 0.0
    assert _bits(rows_a) == _bits(rows_b), _first_difference(rows_a, rows_b)
    assert _bits(la.seq[:la.n]) == _bits(lb.seq[:lb.n])
    assert list(la.flags) == list(lb.flags)
    for name in la.flags:
        assert _bits(la.flags[name][:la.n]) == _bits(lb.flags[name][:lb.n]), name
    assert list(la.diagnostics) == list(lb.diagnostics)
    for name in la.diagnostics:
        assert _bits(la.diagnostics[name][:la.n]) == _bits(lb.diagnostics[name][:lb.n]), name
    sa, sb = (summarize(r, np.array([0.1, 0.1])) for r in (a, b))
    for s in (sa, sb):
        s.pop("wall_s", None)
    assert sa == sb


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    bad = np.argwhere(a.view(np.int64) != b.view(np.int64))
    cols = [n for name, width in ROW_LAYOUT for n in [name] * max(width, 1)]
    k, c = bad[0]
    return f"{len(bad)} values differ, first at row {k}, column {cols[c]}: {a[k, c]!r} {b[k, c]!r}"


def _both(preset: str, reference, duration: float, **kw):
    a = _run(False, preset, reference, duration, **dict(kw))
    b = _run(True, preset, reference, duration, **dict(kw))
    assert a.compiled_steps == 0
    assert b.compiled_steps > 0.9 * b.steps   # the compiled path ran (almost) every step
    _assert_same(a, b)
    return a, b


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
@pytest.mark.parametrize("backlash", [True, False])
@pytest.mark.parametrize("safe", [True, False])
def test_scenario_is_the_same_run(preset, backlash, safe) -> None:
    a, _ = _both(preset, make_reference("paper"), 1.5, backlash=backlash, safe=safe)
    assert a.stop_reason == "completed"
    if preset == "quanser-heli" and safe:   # the layer's clamp and flag were exercised
        assert a.log.flags["saturated"][:a.log.n].any()


@pytest.mark.parametrize("backlash", [True, False])
def test_two_physics_substeps_a_control_step(backlash) -> None:
    """The twin's substeps (the follower clamped before each, the time added per substep)."""
    a, _ = _both("paper/2", make_reference("paper"), 1.0, backlash=backlash)
    assert a.stop_reason == "completed"


@pytest.mark.parametrize("lock", ["yaw", "pitch"])
def test_a_locked_axis_is_the_same_run(lock) -> None:
    """``--lock``: the twin's equality on one axis; the paper reference moves the locked
    axis, so the run breaches, inside a chunk (step 291 on yaw, 611 on pitch)."""
    a, _ = _both("quanser-heli", make_reference("paper"), 1.0, lock=lock)
    assert a.stop_reason.startswith("constraint breach") and 200 < a.steps < 1000


def test_past_a_run_log_block_and_a_takeoff_from_rest() -> None:
    """Longer than a run-log block (4096 rows: the roll at the Python step), from rest at
    a pose away from the scenario's start (the take-off plan tabulated like any reference)."""
    a, _ = _both("paper", make_reference("paper"), 4.5, initial=np.array([-0.3, 0.2, 0, 0]),
                 takeoff=TakeOffPlanner())
    assert a.takeoff_steps > 100 and a.stop_reason == "completed" and a.log.n > 4096


class _Jump:
    """The paper reference, then ``offset`` rad on pitch from ``at`` s (a breach, or a move
    out of the envelope); ``raise_at``: a ValueError from that time on."""

    def __init__(self, at: float, offset: float = 0.0, ramp: float = 0.0,
                 raise_at: float = math.inf, rate: float = 0.0) -> None:
        self.base, self.at, self.offset, self.ramp = make_reference("paper"), at, offset, ramp
        self.raise_at, self.rate = raise_at, rate

    def __call__(self, t: float) -> Reference:
        if t >= self.raise_at:
            raise ValueError(f"no reference at t={t!r}")
        r = self.base(t)
        if t < self.at:
            return r
        y, v, a = r.y_d.copy(), r.yd_dot.copy(), r.yd_ddot.copy()
        y[0] += self.offset + self.ramp * (t - self.at)
        v[0] += self.ramp + self.rate
        return Reference(y, v, a)


def test_a_streamed_log_gives_the_same_summary() -> None:
    """keep_log=False (the log in chunks, the figures as it goes): the same summary."""
    runs = [run_closed_loop(_law("paper"), _rig("paper"), make_reference("paper"), 9.0,
                            compiled=compiled, keep_log=False, meta={"k_a": [0.1, 0.1]})
            for compiled in (False, True)]
    assert runs[1].compiled_steps > 8000
    sa, sb = (summarize(r, np.array([0.1, 0.1])) for r in runs)
    for s in (sa, sb):
        s.pop("wall_s", None)
    assert sa == sb and sa["steps"] == 9000


def test_a_mujoco_callback_leaves_the_python_loop() -> None:
    import mujoco

    law, rig = _law("paper"), _rig("paper")
    mujoco.set_mjcb_control(lambda m, d: None)
    try:
        assert compiled_mod.compiled_loop(law, rig) is None
    finally:
        mujoco.set_mjcb_control(None)
    assert compiled_mod.compiled_loop(law, rig) is not None


def test_a_constraint_breach_stops_at_the_same_step() -> None:
    a, b = _both("paper", _Jump(0.4321, offset=0.15), 1.0)
    assert a.stop_reason.startswith("constraint breach") and 400 < a.steps < 500


def test_an_envelope_breach_stops_at_the_same_step() -> None:
    """The paper reference peaks at 0.1745 rad pitch; a ramp of 0.2 rad/s on it from 0.3 s
    leaves an envelope that ends at 0.25 rad."""
    env = Envelope(pitch=(-1.0, 0.25))
    a, b = _both("paper", _Jump(0.3, ramp=0.2), 3.0, envelope=env)
    assert "EnvelopeBreach" in a.stop_reason and 400 < a.steps < 3000


def test_a_reference_error_stops_at_the_same_step() -> None:
    a, b = _both("quanser-heli", _Jump(math.inf, raise_at=0.777), 1.0)
    assert a.stop_reason.startswith("ValueError") and a.steps == 777


def test_a_reference_the_log_refuses_stops_at_the_same_step() -> None:
    """From 0.5 s the reference's y_d is a list: the law takes it, the run log refuses it
    (ValueError naming y_d), on both paths at the same step."""
    base = make_reference("paper")

    def listed(t: float) -> Reference:
        r = base(t)
        return r if t < 0.5 else Reference([*r.y_d.tolist()], r.yd_dot, r.yd_ddot)

    a, b = _both("paper", listed, 1.0)
    assert "'y_d'" in a.stop_reason and a.steps == 500


def test_an_unstable_twin_stops_at_the_same_step() -> None:
    """A reference rate of 1e25 rad/s drives u_d (no limits on ``paper``) past what MuJoCo
    takes (no gear: the command is the motor's ctrl): its warning, the twin's
    SimulationUnstable, at the same step."""
    a, b = _both("paper", _Jump(0.6, rate=1e25), 1.0, safe=False, backlash=False)
    assert a.stop_reason.startswith("SimulationUnstable") and 500 < a.steps < 700


def test_the_saturated_flag_of_an_earlier_run_carries_over() -> None:
    """The layer's ``saturated`` is not reset by open/arm: a second run's first samples
    report the first run's last command (as the Python loop does)."""
    runs = []
    for compiled in (False, True):
        rig = _rig("quanser-heli")
        run_closed_loop(_law("quanser-heli"), rig, make_reference("paper"), 0.3,
                        compiled=compiled)
        rig.saturated = True
        runs.append(run_closed_loop(_law("quanser-heli"), rig, make_reference("paper"), 0.3,
                                    compiled=compiled))
    assert runs[0].log.flags["saturated"][0] and runs[1].compiled_steps > 0
    _assert_same(*runs)


def test_the_chunks_cache_is_keyed_on_every_file_it_is_built_from() -> None:
    """numba links the law's step and the encoders into the chunk's cache entry: its key
    must name their files (controllers/_jit_cache.py), or an edit of one runs stale code."""
    from controllers._jit_cache import _module_file, dependency_files
    from twin.run import _compiled_kernel as kern

    named = {_module_file(m).resolve() for m in kern.SOURCES}
    assert dependency_files(kern.run_chunk) <= named


def test_where_it_does_not_apply() -> None:
    """Another law, the numpy backend, a short watchdog: the Python loop runs."""
    plant = PRESETS["paper"]
    lqr = make_controller("lqr", plant.model(), plant.control_period)
    assert compiled_mod.compiled_loop(lqr, _rig("paper")) is None
    numpy_law = make_controller("annibocc", plant.model(), plant.control_period,
                                backend="numpy")
    assert compiled_mod.compiled_loop(numpy_law, _rig("paper")) is None
    assert compiled_mod.compiled_loop(_law("paper"), _rig("paper", watchdog_s=0.002)) is None
    assert compiled_mod.compiled_loop(_law("paper"), _rig("quanser-aero")) is None
    # a timeout over two periods does not shorten a chunk (the lockstep twin's samples come
    # a period after each command; the layer's state is committed after each chunk)
    short = compiled_mod.compiled_loop(_law("paper"), _rig("paper", watchdog_s=0.0021))
    assert short is not None and short.chunk == compiled_mod.CHUNK_STEPS
    assert compiled_mod.compiled_loop(_law("paper"), _rig("paper", watchdog_s=None)).chunk \
        == compiled_mod.CHUNK_STEPS
