"""Each safety promise of the README, held by a test that fails when the promise breaks.

Every check that has an axis or a sign is parametrized over both axes and both signs, and
the two axes get different bounds (voltage limits, k_a, envelope), so that a slip of index
or sign cannot pass. In-process only (no sockets; ``test_safety_wire.py`` has those).
docs/safety_tests.md lists the bugs these tests were shown to catch.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from controllers.annibocc import ANNIBOCC
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.base import ControlOutput, Reference
from controllers.blf import check_constraint
from controllers.errors import ConstraintBreach
from twin.errors import NonFiniteCommand
from twin.hal import EnvelopeBreach, NotArmed, SafeRig, StateSample
from twin.hal.base import RigBase, RigWatchdogTripped
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import ACTIVE_ARMED, ACTIVE_WATCHDOG, STOP_SHIFT, stop_code
from twin.hal.safety import Envelope
from twin.plant.params import PRESETS, load_params
from twin.run.loop import run_closed_loop, summarize
from twin.run.metrics import RunMetrics

AXES = (0, 1)
SIGNS = (1.0, -1.0)
BAD = (math.nan, math.inf, -math.inf)


class _FakeRig(RigBase):
    """A backend that records what it is sent; its measured (and true) state is set by
    the test. ``true_state=None`` is a real rig, which does not know its true state."""

    def __init__(self, preset: str = "quanser-heli", state=(0.0, 0.0, 0.0, 0.0),
                 true_state=None) -> None:
        self.params = load_params(preset)
        self.period = self.params.control_period
        self.state = np.array(state, dtype=float)
        self.true_state = None if true_state is None else np.array(true_state, dtype=float)
        self.sent: list[np.ndarray] = []
        self.armed = False
        self.k = 0

    def open(self) -> None: ...
    def arm(self) -> None: self.armed = True
    def disarm(self) -> None: self.armed = False
    def close(self) -> None: self.armed = False

    def read(self) -> StateSample:
        self.k += 1
        true = None if self.true_state is None else self.true_state.copy()
        return StateSample(self.k, self.k * self.period, self.state.copy(), np.zeros(2), true)

    def write(self, u: np.ndarray) -> None:
        self.sent.append(np.array(u, dtype=float))
        self.last_sent = self.sent[-1]


def _armed(back: _FakeRig, **kw) -> SafeRig:
    rig = SafeRig(back, **kw)
    rig.open()
    rig.arm()
    rig.read()
    return rig


def _on(axis: int, value: float, other: float = 0.0) -> np.ndarray:
    u = np.full(2, other)
    u[axis] = value
    return u


# --------------------------------------------------------------------- safety layer
@pytest.mark.parametrize("bad", BAD, ids=("nan", "inf", "-inf"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_a_non_finite_command_on_either_axis_disarms_and_sends_nothing(axis, bad) -> None:
    back = _FakeRig()
    rig = _armed(back)
    with pytest.raises(NonFiniteCommand, match="non-finite command u_d=.*rig disarmed"):
        rig.write(_on(axis, bad, other=1.0))
    assert back.sent == [] and not back.armed and not rig.armed
    assert "non-finite command" in rig.stop_reason
    with pytest.raises(NotArmed):
        rig.write(np.ones(2))
    assert back.sent == []


@pytest.mark.parametrize("sign", SIGNS, ids=("pos", "neg"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_the_clamp_holds_each_axis_and_sign_at_its_own_limit(axis, sign) -> None:
    back = _FakeRig("quanser-heli")          # limits 24 V pitch, 15 V yaw: unequal
    limits = back.params.voltage_limits
    assert limits[0] != limits[1]
    rig = _armed(back)
    rig.write(_on(axis, sign * 1000.0, other=-sign * 1.0))
    want = _on(axis, sign * limits[axis], other=-sign * 1.0)
    np.testing.assert_array_equal(back.sent[-1], want)
    np.testing.assert_array_equal(rig.last_sent, want)
    assert rig.read().flags["saturated"] is True
    for inside in (0.5 * limits[axis], limits[axis]):   # inside and on the limit: untouched
        rig.write(_on(axis, sign * inside, other=sign * 1.0))
        np.testing.assert_array_equal(back.sent[-1], _on(axis, sign * inside, other=sign))
        assert rig.read().flags["saturated"] is False


def test_the_safety_layer_state_is_exact_at_every_step_of_its_lifecycle() -> None:
    """The flags, last_sent, stop_reason and read-only limits, from construction on: no
    voltage and no stale flag before arm, after a trip, a clear, a disarm and an open."""
    back = _FakeRig(true_state=(0.1, 0.2, 0.3, 0.4))
    rig = SafeRig(back)
    assert rig.armed is False and rig.saturated is False and rig.watchdog_latched is False
    assert rig.stop_reason is None and rig.last_sent.shape == (2,) and not rig.last_sent.any()
    with pytest.raises(NotArmed, match="no voltage is applied"):
        rig.write(np.ones(2))                       # constructed, never armed
    with pytest.raises(ValueError):
        rig.voltage_limits[0] = 1e3                 # read-only: assign a new array instead
    rig.open()
    s = rig.read()
    assert s.flags["armed"] is False and s.flags["saturated"] is False
    assert s.flags["watchdog"] is False
    np.testing.assert_array_equal(s.true_state, back.true_state)   # passed through
    rig.arm()
    assert rig.armed is True and rig.stop_reason is None
    rig.write(np.ones(2))                           # a write before any read
    rig.read()
    rig.write(np.ones(2))
    assert rig.read().flags["armed"] is True
    rig.clear_watchdog()
    assert rig.read().flags["watchdog"] is False and rig.watchdog_latched is False
    rig.disarm()
    assert rig.read().flags["armed"] is False
    assert rig.last_sent.shape == (2,) and not rig.last_sent.any()
    rig.open()
    assert rig.armed is False and rig.stop_reason is None and rig.last_sent.shape == (2,)
    with pytest.raises(AttributeError, match="rig"):
        _ = SafeRig.__new__(SafeRig).rig            # no recursion before __init__


@pytest.mark.parametrize("limits, want", [((5.0, 3.0), (5.0, 3.0)), (10.0, (10.0, 10.0)),
                                          ((7.0,), (7.0, 7.0))])
def test_given_voltage_limits_replace_the_presets(limits, want) -> None:
    """[Vp, Vy] or one limit for both channels; the preset's (24/15 V) are then unused."""
    back = _FakeRig("quanser-heli")
    rig = _armed(back, voltage_limits=np.asarray(limits))
    rig.write(np.array([100.0, -100.0]))
    np.testing.assert_array_equal(back.sent[-1], [want[0], -want[1]])


def test_the_default_envelope_is_the_stops_widened_by_the_margin() -> None:
    p = load_params("quanser-heli")
    env = Envelope.for_params(p, margin=0.01)
    assert env.pitch == (p.pitch_min - 0.01, p.pitch_max + 0.01)
    assert SafeRig(_FakeRig("quanser-heli")).envelope == Envelope.for_params(p)


def test_a_state_that_is_not_a_float_array_is_still_held_to_the_envelope() -> None:
    back = _FakeRig()
    rig = _armed(back, envelope=_ENV)
    back.state = [0.0, 0.0, 0.0, 0.0]
    rig.read()
    back.read = lambda: StateSample(9, 1.0, [0.7, 0.0, 0.0, 0.0], np.zeros(2))   # a list
    with pytest.raises(EnvelopeBreach, match=r"pitch 0\.7000 rad outside \[-0\.5000, 0\.6000\]"):
        rig.read()


_ENV = Envelope(pitch=(-0.5, 0.6), yaw=(-1.0, 2.0), rate=(3.0, 4.0))
#: (state index, the bound on the positive side, on the negative side)
_ENV_BOUNDS = {"pitch": (0, 0.6, -0.5), "yaw": (1, 2.0, -1.0), "pitch_rate": (2, 3.0, -3.0),
               "yaw_rate": (3, 4.0, -4.0)}


@pytest.mark.parametrize("sign", SIGNS, ids=("pos", "neg"))
@pytest.mark.parametrize("which", list(_ENV_BOUNDS))
def test_the_envelope_holds_each_bound_on_each_side(which, sign) -> None:
    i, hi, lo = _ENV_BOUNDS[which]
    bound = hi if sign > 0 else lo
    inside, outside = np.zeros(4), np.zeros(4)
    inside[i], outside[i] = bound, bound + sign * 1e-6
    assert _ENV.violation(inside) is None and _ENV.contains(*inside)
    assert _ENV.violation(outside) is not None and not _ENV.contains(*outside)
    back = _FakeRig()
    rig = _armed(back, envelope=_ENV)
    back.state = inside
    rig.read()
    back.state = outside
    with pytest.raises(EnvelopeBreach) as info:
        rig.read()
    assert not back.armed and "envelope breach" in rig.stop_reason
    name = which.split("_")[0] if i < 2 else "rates"
    assert str(info.value).startswith(name) and str(info.value) == _ENV.violation(outside)
    if i < 2:                                  # the message names both bounds
        assert f"[{lo:.4f}, {hi:.4f}]" in str(info.value)


# --------------------------------------------------------------------- barrier checks
_K_A = (0.1, 0.3)                # unequal bounds: a check against the other axis' k_a fails
MODEL = PRESETS["paper"].model()
DT = PRESETS["paper"].control_period


def _controller(form: str):
    if form == "batch":
        return BatchANNIBOCC(MODEL, DT, 1, k_a=_K_A)
    return ANNIBOCC(MODEL, DT, backend=form, k_a=_K_A)


def _compute(ctl, x: np.ndarray) -> np.ndarray:
    ref = Reference.constant([0.0, 0.0])
    if isinstance(ctl, BatchANNIBOCC):
        return ctl.compute(0.5, x[None], ref).u_d[0]
    return ctl.compute(0.5, x, ref).u_d


@pytest.mark.parametrize("sign", SIGNS, ids=("pos", "neg"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
@pytest.mark.parametrize("form", ["numpy", "numba", "batch"])
def test_the_barrier_breaches_on_each_axis_and_sign_before_dividing(form, axis, sign) -> None:
    if form == "numba":
        pytest.importorskip("numba")
    ctl = _controller(form)
    k_a = _K_A[axis]
    for z in (k_a, 1.01 * k_a, 3.0 * k_a):       # on the bound and past it
        x = np.zeros(4)
        x[axis] = sign * z
        with pytest.raises(ConstraintBreach) as info:
            _compute(ctl, x)
        assert info.value.axis == axis and info.value.k_a == pytest.approx(k_a)
        assert info.value.z1 == pytest.approx(sign * z)
        with pytest.raises(ConstraintBreach):
            check_constraint(x[:2], np.array(_K_A))
    weights = ctl.weights if not isinstance(ctl, BatchANNIBOCC) else ctl.weights[0]
    assert not weights.any() and not np.asarray(ctl.u_prev).any()   # nothing committed
    x = np.zeros(4)
    x[axis] = sign * 0.9 * k_a            # inside: a finite command, the barrier's sign
    u = _compute(ctl, x)
    assert np.all(np.isfinite(u))
    check_constraint(x[:2], np.array(_K_A))


@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_the_compiled_barrier_term_has_the_sign_of_the_error(axis) -> None:
    """Just inside the bound the barrier term dominates: the command of +z and -z differ
    in sign on the axis' own channel pair, and the compiled step equals numpy's."""
    pytest.importorskip("numba")
    out = {}
    for form in ("numpy", "numba"):
        for sign in SIGNS:
            x = np.zeros(4)
            x[axis] = sign * 0.999 * _K_A[axis]
            out[form, sign] = _compute(_controller(form), x)
    for sign in SIGNS:
        np.testing.assert_allclose(out["numba", sign], out["numpy", sign], rtol=1e-9)
    assert not np.allclose(out["numpy", 1.0], out["numpy", -1.0])


def test_the_barrier_functions_compute_in_float64_and_name_the_time() -> None:
    """Whatever the input's dtype (float32 from a log, Python floats), the barrier's
    values are float64 ones, and a breach carries the time it was asked about."""
    from controllers.blf import blf_potential, blf_term, blf_term_derivative

    z64, k64 = np.array([0.0999, -0.2999]), np.array(_K_A)
    z32, k32 = z64.astype(np.float32), k64.astype(np.float32)
    for f in (blf_term, blf_term_derivative, blf_potential):
        want = f(z32.astype(np.float64), k32.astype(np.float64))
        got = f(z32, k32)
        assert np.asarray(got).dtype == np.float64
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(f(z64.tolist(), list(_K_A)), f(z64, k64))
    with pytest.raises(ConstraintBreach) as info:
        check_constraint(np.array([0.0, 0.4]), k64, t=1.25)
    assert info.value.t == 1.25 and info.value.axis == 1


# --------------------------------------------------------------------- outcomes, metrics
@pytest.mark.parametrize("sign", SIGNS, ids=("pos", "neg"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_breaches_are_judged_against_each_axis_own_k_a(axis, sign) -> None:
    k_a = np.array(_K_A)
    err = np.zeros((5, 1, 2))
    err[:, 0, axis] = sign * 0.2            # past pitch's 0.1, inside yaw's 0.3
    zeros = np.zeros_like(err)
    m = RunMetrics(1, k_a)
    m.add(err, zeros, zeros)
    s = m.summary(0, period=1e-3, stopped_early=False, stop_reason="completed",
                  breached=False, wall_s=0.0)
    assert s["constraint_breaches"] == (5 if axis == 0 else 0)
    assert s["max_error_over_ka"][axis] == pytest.approx(0.2 / _K_A[axis])
    assert s["max_error_over_ka"][1 - axis] == 0.0
    step = RunMetrics(2, k_a)         # a sweep's path: one step of several rigs at a time
    row = np.zeros((2, 2))
    row[1, axis] = sign * _K_A[axis]      # on the bound counts
    step.add(row, np.zeros((2, 2)), np.zeros((2, 2)))
    assert step.breaches.tolist() == [0, 1]


class _Hold:
    name = "hold"

    def reset(self) -> None: ...
    def describe(self) -> dict[str, object]: return {}

    def compute(self, t, x, ref) -> ControlOutput:
        return ControlOutput(u_d=np.zeros(2))


def _zero_reference(t: float) -> Reference:
    return Reference.constant([0.0, 0.0])


@pytest.mark.parametrize("sign", SIGNS, ids=("pos", "neg"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_the_summary_of_a_real_rig_uses_the_measured_state(axis, sign) -> None:
    """A rig that does not know its true state: the error is measured minus reference,
    never the reference against itself (zero error, zero breaches)."""
    k_a = np.array(_K_A)
    state = np.zeros(4)
    state[axis] = sign * 1.5 * k_a[axis]
    result = run_closed_loop(_Hold(), _FakeRig(state=state), _zero_reference, 0.01)
    s = summarize(result, k_a)
    n = s["steps"]
    assert n == 10
    assert s["max_abs_error_rad"][axis] == pytest.approx(1.5 * k_a[axis])
    assert s["rms_error_rad"][axis] == pytest.approx(1.5 * k_a[axis])
    assert s["constraint_breaches"] == n


class _Command:
    """A fixed command [Vp, Vy]."""

    name = "command"

    def __init__(self, u) -> None:
        self.u = np.array(u, dtype=float)

    def reset(self) -> None: ...
    def describe(self) -> dict[str, object]: return {}

    def compute(self, t, x, ref) -> ControlOutput:
        return ControlOutput(u_d=self.u.copy())


def test_the_summary_reports_the_command_the_clamp_and_how_the_run_ended() -> None:
    back = _FakeRig("quanser-heli")                 # limits 24 / 15 V
    result = run_closed_loop(_Command([100.0, -1.0]), SafeRig(back), _zero_reference, 0.01)
    s = summarize(result, np.array(_K_A))
    assert s["stop_reason"] == "completed" and s["stopped_early"] is False
    assert s["outcome"] == "completed" and s["samples_missed"] == 0
    assert s["max_abs_u_d"] == [100.0, 1.0] and s["saturated_fraction"] == [1.0, 0.0]


class _Skipping(_FakeRig):
    """A rig whose samples skip ``gap`` sequence numbers each (samples never read)."""

    def __init__(self, gap: int) -> None:
        super().__init__()
        self.gap = gap

    def read(self) -> StateSample:
        s = super().read()
        return StateSample(1 + (self.k - 1) * (self.gap + 1), s.t, s.state, s.tau)


@pytest.mark.parametrize("steps, gap", [(1, 3), (2, 0), (2, 1), (10, 2)])
def test_the_summary_counts_the_samples_never_read(steps, gap) -> None:
    rig = _Skipping(gap)
    result = run_closed_loop(_Hold(), rig, _zero_reference, steps * rig.period)
    s = summarize(result, np.array(_K_A), max_missed=5)
    assert s["steps"] == steps and s["samples_missed"] == (steps - 1) * gap
    assert s["max_missed"] == 5
    assert (s["outcome"] == "completed") == ((steps - 1) * gap <= 5), s["outcome"]


def test_the_take_off_is_summarized_apart_and_its_breaches_count() -> None:
    """A run whose first 4 steps took off (breaching pitch) and whose 6 scenario steps
    did not: the scenario's figures are its own, the take-off's are under ``takeoff``, and
    its breaches still make the run "breached"."""
    from dataclasses import replace

    rig = _FakeRig()
    states = [np.array([1.5 * _K_A[0], 0.0, 0.0, 0.0])] * 4 + [np.zeros(4)] * 6
    read = rig.read
    rig.read = lambda: replace(read(), state=states[min(rig.k, len(states)) - 1].copy())
    result = run_closed_loop(_Hold(), rig, _zero_reference, 10 * rig.period)
    result = replace(result, takeoff_steps=4, takeoff={"from": [0.15, 0.0]})
    s = summarize(result, np.array(_K_A))
    assert s["steps"] == 6 and s["constraint_breaches"] == 0 and s["max_abs_error_rad"] == [0, 0]
    tk = s["takeoff"]
    assert tk["steps"] == 4 and tk["completed"] is True and tk["from"] == [0.15, 0.0]
    assert tk["constraint_breaches"] == 4
    assert tk["max_abs_error_rad"][0] == pytest.approx(1.5 * _K_A[0])
    assert s["outcome"] == "breached"
    early = replace(result, takeoff_steps=10)           # stopped during the take-off
    assert summarize(early, np.array(_K_A))["takeoff"]["completed"] is False


@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_the_summary_of_the_twin_uses_its_true_state(axis) -> None:
    measured, true = np.zeros(4), np.zeros(4)
    measured[axis], true[axis] = 0.05, -0.02
    result = run_closed_loop(_Hold(), _FakeRig(state=measured, true_state=true),
                             _zero_reference, 0.01)
    s = summarize(result, np.array(_K_A))
    assert s["max_abs_error_rad"][axis] == pytest.approx(0.02)


# --------------------------------------------------------------------- host link checks
def _host() -> MavlinkRig:
    host = MavlinkRig("udpout:127.0.0.1:9", load_params("paper"))
    host.rig_id, host.rig_addr = (1, 1), ("127.0.0.1", 14560)
    host.armed = True
    return host


def _sample(active: int) -> StateSample:
    """What the host makes of an ACTUATOR_OUTPUT_STATUS whose ``active`` is given."""
    host = _host()
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    for m in (codec.hil_state_quaternion_encode(2000, (1.0, 0.0, 0.0, 0.0), 0, 0, 0, 0, 0,
                                                0, 0, 0, 0, 0, 0, 0, 0, 0),
              codec.actuator_output_status_encode(2000, active, [0.0] * 32)):
        host._handle(parser.parse_char(bytearray(m.pack(codec))), host.rig_addr)
    assert host._latest is not None
    return host._latest


@pytest.mark.parametrize("cause", ["watchdog", "none"])
def test_the_host_stops_on_the_rigs_watchdog_bit_while_it_says_armed(cause) -> None:
    """The rig latched its watchdog but still reports armed (its session is open): the
    host must stop; a rig that sets only the bit (no cause) stops it too."""
    s = _sample(ACTIVE_ARMED | ACTIVE_WATCHDOG | (stop_code(cause) << STOP_SHIFT))
    assert s.flags["rig_armed"] and s.flags["rig_watchdog"]
    host = _host()
    with pytest.raises(RigWatchdogTripped):
        host._check_stopped(s)
    assert not host.armed
    _host()._check_stopped(_sample(ACTIVE_ARMED | 0b11))   # armed, no latch: runs on


def _frames(src: tuple[int, int]) -> list:
    codec = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    parser = mavlink2.MAVLink(None)
    return [parser.parse_char(bytearray(m.pack(codec))) for m in (
        codec.hil_state_quaternion_encode(2000, (1.0, 0.0, 0.0, 0.0), 0, 5.0, 0, 0, 0, 0, 0,
                                          0, 0, 0, 0, 0, 0, 0),
        codec.actuator_output_status_encode(2000, ACTIVE_ARMED | 0b11, [0.0] * 32))]


@pytest.mark.parametrize("who", ["other system", "other component", "other address"])
def test_the_host_takes_state_only_from_its_rigs_address_and_ids(who) -> None:
    host = _host()
    src, addr = (1, 1), host.rig_addr
    if who == "other system":
        src = (2, 1)
    elif who == "other component":
        src = (1, 2)
    else:
        addr = ("127.0.0.1", 14561)
    for msg in _frames(src):
        host._handle(msg, addr)
    assert host._latest is None and host.quality.foreign == 2
    for msg in _frames((1, 1)):                     # the rig itself: accepted
        host._handle(msg, host.rig_addr)
    assert host._latest is not None and host.quality.foreign == 2


# --------------------------------------------------------------------- recorder
class _CountingStream:
    """A rerun stream whose flushes are counted (everything else passes through)."""

    def __init__(self, rec) -> None:
        self._rec = rec
        self.flushes: list[float] = []

    def flush(self, *args, **kwargs):
        self.flushes.append(time.monotonic())
        return self._rec.flush(*args, **kwargs)

    def __getattr__(self, name: str):
        return getattr(self._rec, name)


@pytest.mark.parametrize("interval", [0.02, 30.0])
def test_the_recorder_flushes_every_flush_interval(tmp_path: Path, interval: float) -> None:
    from twin.recording.recorder import recorder_for_cli
    from twin.run.runlog import RunLog

    rec = recorder_for_cli(tmp_path / "run.rrd", flush_interval_s=interval)
    assert rec.flush_interval_s == interval
    counting = _CountingStream(rec.rec)
    rec.rec = counting
    rec.start({"k_a": list(_K_A)}, RunLog(10))
    t0 = time.monotonic()
    threading.Event().wait(0.6)
    rec._stop.set()
    rec._thread.join(5.0)
    background = [t for t in counting.flushes if t > t0]
    if interval < 0.1:
        assert len(background) >= 6, background      # about 30 in 0.6 s; 2 at the default
    else:
        assert background == []
    rec.rec = counting._rec
    rec.close()


# --------------------------------------------------------------------- calibration
def test_a_parameter_calibrate_reports_held_keeps_its_base_value() -> None:
    """A constant step ties B1, L and Kpp: each held one is the base's value exactly in
    the fitted set, in the summary, and named held in its source line."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from test_calibration import RATE, _base, _hidden, _log

    from twin.calibration.calibrate import calibrate

    rng = np.random.default_rng(3)
    base = _base()
    lg = _log(_hidden(base, rng), "yaw", np.tile([12.0, 0.0], (int(4 * RATE), 1)), rng)
    cal = calibrate([lg], base, starts=1)
    held = [t.held for t in cal.fit.ties if not t.kept]
    assert held, cal.fit.ties
    params = cal.summary()["parameters"]
    for name in held:
        assert name not in cal.fit.fitted
        assert getattr(cal.fitted, name) == getattr(base, name), name
        assert params[name]["value"] == params[name]["base"] and not params[name]["identified"]
    assert f"held: {', '.join(held)}" in cal.fitted.source
    for name in cal.fit.fitted:          # the fit did move what it fitted
        assert name in params
    assert any(getattr(cal.fitted, n) != getattr(base, n) for n in cal.fit.fitted)
