"""The shared safety layer (twin.hal.safety.SafeRig): arming, clamping, NaN, envelope,
watchdog, stop paths. In-process only (no sockets)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from controllers import make_controller, make_reference
from twin.errors import NonFiniteCommand
from twin.hal import EnvelopeBreach, NotArmed, RigError, SafeRig, StateSample, open_rig
from twin.hal.base import RigBase
from twin.hal.safety import Envelope
from twin.hal.sim import SimRig
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop


def _armed(uri: str = "sim:quanser-heli", **kw: object) -> SafeRig:
    rig = open_rig(uri, **kw)
    assert isinstance(rig, SafeRig)
    rig.open()
    rig.arm()
    return rig


def test_open_rig_wraps_every_backend_in_the_safety_layer() -> None:
    rig = open_rig("sim:")
    assert isinstance(rig, SafeRig) and isinstance(rig.rig, SimRig)
    assert rig.params.name == "paper"
    assert open_rig("sim:quanser-heli").params.name == "quanser-heli"
    with pytest.raises(RigError):
        open_rig("bogus:thing")


def test_no_voltage_before_arm_or_after_disarm_and_close() -> None:
    rig = open_rig("sim:quanser-heli")
    rig.open()
    twin = rig.twin
    with pytest.raises(NotArmed):
        rig.write(np.array([10.0, 5.0]))
    assert twin.steps == 0 and np.all(rig.last_sent == 0)
    rig.arm()
    rig.read()
    rig.write(np.array([1.0, 1.0]))
    assert twin.steps == 1
    rig.disarm()
    with pytest.raises(NotArmed):
        rig.write(np.array([1.0, 1.0]))
    rig.close()
    with pytest.raises(NotArmed):
        rig.write(np.array([1.0, 1.0]))
    assert twin.steps == 1 and np.all(rig.last_sent == 0)


def test_clamps_to_preset_voltage_limits_and_flags_saturation() -> None:
    rig = _armed()
    rig.read()
    rig.write(np.array([100.0, -100.0]))
    np.testing.assert_array_equal(rig.last_sent, [24.0, -15.0])
    assert rig.read().flags["saturated"] is True
    rig.write(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(rig.last_sent, [1.0, -1.0])
    flags = rig.read().flags
    assert flags["saturated"] is False and flags["armed"] is True and flags["watchdog"] is False


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_is_rejected_and_disarms(bad: float) -> None:
    rig = _armed()
    rig.read()
    state = rig.twin.state
    with pytest.raises(NonFiniteCommand):
        rig.write(np.array([bad, 0.0]))
    np.testing.assert_array_equal(rig.twin.state, state)
    assert not rig.armed and not rig.rig.armed
    with pytest.raises(NotArmed):
        rig.write(np.zeros(2))


def test_envelope_breach_disarms_once_with_a_typed_error() -> None:
    env = Envelope(pitch=(-0.05, 0.05))
    rig = _armed("sim:quanser-heli", envelope=env)
    rig.read()
    with pytest.raises(EnvelopeBreach):
        for _ in range(2000):
            rig.write(np.array([24.0, 0.0]))
            rig.read()
    assert not rig.armed and "envelope" in rig.stop_reason
    sample = rig.read()  # no second raise after the stop; the sample is still readable
    assert sample.flags["armed"] is False
    with pytest.raises(NotArmed):
        rig.write(np.array([24.0, 0.0]))


class _ClockRig(RigBase):
    """A fake backend whose clock the test moves (a free-running rig)."""

    def __init__(self) -> None:
        self.params = load_params("quanser-heli")
        self.period = self.params.control_period
        self.t = 0.0
        self.sent: list[np.ndarray] = []
        self.armed = False

    def open(self) -> None: ...
    def arm(self) -> None: self.armed = True
    def disarm(self) -> None: self.armed = False
    def close(self) -> None: self.armed = False

    def read(self) -> StateSample:
        return StateSample(seq=0, t=self.t, state=np.zeros(4), tau=np.zeros(2))

    def write(self, u: np.ndarray) -> None:
        self.sent.append(np.array(u))


def test_host_watchdog_latches_zero_until_explicit_clear() -> None:
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=0.1)
    rig.open()
    rig.arm()
    rig.read()
    rig.write(np.array([5.0, 5.0]))
    back.t = 0.05
    rig.read()
    rig.write(np.array([5.0, 5.0]))
    np.testing.assert_array_equal(back.sent[-1], [5.0, 5.0])
    back.t = 0.3  # the host loop stalled for 0.25 s of rig time
    assert rig.read().flags["watchdog"] is True
    rig.write(np.array([5.0, 5.0]))
    np.testing.assert_array_equal(back.sent[-1], [0.0, 0.0])
    back.t = 0.301
    rig.read()
    rig.write(np.array([5.0, 5.0]))  # still latched
    np.testing.assert_array_equal(back.sent[-1], [0.0, 0.0])
    rig.clear_watchdog()
    rig.read()
    rig.write(np.array([5.0, 5.0]))
    np.testing.assert_array_equal(back.sent[-1], [5.0, 5.0])


def test_stop_paths_zero_outputs_even_when_the_controller_raises() -> None:
    plant = load_params("paper")

    class Boom:
        name = "boom"

        def reset(self) -> None: ...
        def describe(self) -> dict[str, object]: return {}

        def compute(self, t: float, x: np.ndarray, ref: object) -> object:
            if t > 0.01:
                raise ValueError("controller blew up")
            return make_controller("pid", plant.model(), plant.control_period).compute(t, x, ref)

    rig = open_rig("sim:", params=plant)
    result = run_closed_loop(Boom(), rig, make_reference("paper"), 0.1)
    assert result.stopped_early and "blew up" in result.stop_reason
    assert not rig.armed and not rig.rig.armed
    with pytest.raises(NotArmed):
        rig.write(np.zeros(2))


def test_closed_loop_on_sim_logs_the_safety_flags() -> None:
    plant = load_params("quanser-heli")
    ctl = make_controller("pid", plant.model(), plant.control_period)
    result = run_closed_loop(ctl, open_rig("sim:quanser-heli"), make_reference("paper"), 0.2)
    assert not result.stopped_early
    for name in ("armed", "saturated", "watchdog"):
        assert name in result.log.flags
    assert result.log.view("armed").all() and not result.log.view("watchdog").any()


def test_the_safety_flags_join_the_backends_sample_without_changing_it() -> None:
    """A backend that keeps its own sample (no ``fresh_samples``) gets a new sample with its
    flags, its rotor speeds and the safety flags; its own flags dict is left as it was. A
    backend with fresh samples gets the flags added in place (no copy)."""
    w = np.array([210.0, -35.0])

    class _KeptSample(_ClockRig):
        def __init__(self) -> None:
            super().__init__()
            self.sample = StateSample(3, 0.0, np.zeros(4), np.zeros(2), None,
                                      {"rig_watchdog": False}, w)

        def read(self) -> StateSample:
            return self.sample

    back = _KeptSample()
    rig = SafeRig(back)
    rig.open()
    rig.arm()
    got = rig.read()
    assert got is not back.sample and back.sample.flags == {"rig_watchdog": False}
    assert got.flags == {"rig_watchdog": False, "armed": True, "saturated": False,
                         "watchdog": False}
    assert got.seq == 3 and got.rotor_speed is w
    sim = SimRig("paper")
    fresh = SafeRig(sim)
    sample = sim.read()
    sim.read = lambda: sample   # type: ignore[method-assign]
    assert fresh.read() is sample and sample.flags["armed"] is False
    assert set(sample.flags) == {"armed", "saturated", "watchdog"}


def test_commands_before_the_first_read_leave_the_watchdog_quiet() -> None:
    """A host may write before it reads: the watchdog starts at the first read's rig time,
    and the commands go through."""
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=0.1)
    rig.open()
    rig.arm()
    rig.write(np.array([1.0, 1.0]))
    rig.write(np.array([2.0, 2.0]))
    back.t = 0.05
    assert rig.read().flags["watchdog"] is False
    rig.write(np.array([3.0, 3.0]))
    np.testing.assert_array_equal(back.sent[-1], [3.0, 3.0])


@pytest.mark.parametrize("make", [list, tuple, lambda v: np.array(v, dtype=np.float32),
                                  lambda v: np.array(v, dtype=float).reshape(2, 1)],
                         ids=["list", "tuple", "float32", "column"])
def test_a_command_that_is_not_a_float64_pair_gets_the_same_guarantees(make) -> None:
    # write's fast path takes a float64 (2,) array; every other form of two numbers goes
    # through voltage_pair and must be clamped, flagged and NaN-checked the same way
    rig = _armed()
    rig.read()
    rig.write(make([100.0, -100.0]))
    np.testing.assert_array_equal(rig.last_sent, [24.0, -15.0])
    assert rig.last_sent.dtype == np.float64 and rig.read().flags["saturated"] is True
    rig.write(make([1.0, -0.5]))
    np.testing.assert_array_equal(rig.last_sent, [1.0, -0.5])
    assert rig.last_sent.dtype == np.float64 and rig.last_sent.shape == (2,)
    assert rig.read().flags["saturated"] is False
    state = rig.twin.state
    with pytest.raises(NonFiniteCommand):
        rig.write(make([0.0, math.nan]))
    np.testing.assert_array_equal(rig.twin.state, state)
    assert not rig.armed and not rig.rig.armed


def test_a_command_of_the_wrong_size_is_refused_with_a_value_error() -> None:
    rig = _armed()
    rig.read()
    for bad in ([1.0], [1.0, 2.0, 3.0], np.zeros(3), np.zeros((2, 2))):
        with pytest.raises(ValueError):
            rig.write(bad)


@pytest.mark.parametrize("i", range(4), ids=["pitch", "yaw", "pitch_rate", "yaw_rate"])
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan], ids=["inf", "-inf", "nan"])
def test_a_non_finite_state_is_outside_even_an_unlimited_envelope(i: int, bad: float) -> None:
    # the fast test's bounds are clipped to the finite floats: an unlimited axis still
    # refuses an infinite value, and a huge finite one is inside
    unlimited = Envelope(pitch=(-math.inf, math.inf))
    state = np.zeros(4)
    state[i] = 1e300
    assert unlimited.violation(state) is None and unlimited.contains(*state)
    state[i] = bad
    assert unlimited.violation(state) == f"non-finite state {state.tolist()}"
    assert not unlimited.contains(*state)


@pytest.mark.parametrize("make", [list, tuple, lambda v: np.array(v, dtype=np.float32),
                                  lambda v: np.array(v, dtype=float).reshape(4, 1),
                                  lambda v: np.array(v, dtype=float).reshape(2, 2),
                                  lambda v: np.array(v, dtype=object)],
                         ids=["list", "tuple", "float32", "column", "square", "object"])
def test_every_form_of_four_numbers_is_judged_like_a_float64_state(make) -> None:
    env = Envelope(pitch=(-0.5, 0.5), yaw=(-1.0, 1.0), rate=(2.0, 3.0))
    for values in ([0.5, -1.0, 2.0, -3.0], [0.25, 0.0, 0.0, 0.0], [0.75, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0, math.nan], [0.0, 0.0, -2.5, 0.0], [0.0, math.inf, 0, 0]):
        assert env.violation(make(values)) == env.violation(np.array(values)), values
    for bad in (np.zeros(3), [0.0] * 5, np.zeros((2, 3))):   # not four numbers
        with pytest.raises(ValueError):
            env.violation(bad)


def test_new_limits_envelope_and_timeout_take_effect_at_once() -> None:
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=None)
    rig.open()
    rig.arm()
    rig.read()
    limits = np.array([2.0, 1.0])
    rig.voltage_limits = limits
    limits[:] = 100.0                            # the layer holds its own read-only copy
    assert rig.voltage_limits.tolist() == [2.0, 1.0]
    with pytest.raises(ValueError):
        rig.voltage_limits[0] = 5.0
    rig.write(np.array([5.0, -5.0]))
    np.testing.assert_array_equal(back.sent[-1], [2.0, -1.0])
    back.t = 10.0                                # no watchdog: a long stall is quiet
    assert rig.read().flags["watchdog"] is False
    rig.write(np.array([0.5, 0.5]))
    rig.watchdog_s = 0.1                         # judged from the last command on
    back.t = 10.05
    assert rig.read().flags["watchdog"] is False and rig.watchdog_s == 0.1
    back.t = 10.2
    assert rig.read().flags["watchdog"] is True
    rig.clear_watchdog()
    rig.envelope = Envelope(pitch=(0.1, 0.2))    # the rig rests at pitch 0: now outside
    with pytest.raises(EnvelopeBreach, match="pitch 0.0000 rad outside"):
        rig.read()


@pytest.mark.parametrize("bad", [-1.0, math.nan, (24.0, -15.0), (math.nan, 1.0)])
def test_negative_or_nan_voltage_limits_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="voltage limits must be >= 0"):
        SafeRig(_ClockRig(), voltage_limits=np.asarray(bad))


def test_a_command_at_the_limit_is_sent_as_it_is_and_not_flagged() -> None:
    back = _ClockRig()
    rig = SafeRig(back)
    rig.open()
    rig.arm()
    rig.read()
    for u in ([24.0, -15.0], [-24.0, 15.0], [0.0, -0.0]):
        rig.write(np.array(u))
        np.testing.assert_array_equal(back.sent[-1], u)
        assert rig.read().flags["saturated"] is False
    rig.write(np.array([np.nextafter(24.0, 25.0), 0.0]))
    np.testing.assert_array_equal(back.sent[-1], [24.0, 0.0])
    assert rig.read().flags["saturated"] is True


def test_exactly_watchdog_s_without_a_command_is_not_yet_a_stall() -> None:
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=0.125)       # binary-exact times: no rounding at the edge
    rig.open()
    rig.arm()
    back.t = 0.5
    rig.read()
    rig.write(np.array([1.0, 1.0]))
    back.t = 0.625                               # the last command's read + watchdog_s
    assert rig.read().flags["watchdog"] is False
    back.t = np.nextafter(0.625, 1.0)
    assert rig.read().flags["watchdog"] is True


def test_a_tripped_watchdog_stays_latched_over_reads_without_commands() -> None:
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=0.1)
    rig.open()
    rig.arm()
    rig.read()
    rig.write(np.array([1.0, 1.0]))
    for t in (0.3, 0.31, 0.5):                   # reads only: the host is still stalled
        back.t = t
        assert rig.read().flags["watchdog"] is True
    rig.write(np.array([1.0, 1.0]))
    np.testing.assert_array_equal(back.sent[-1], [0.0, 0.0])


def test_a_command_inside_the_limits_reaches_the_backend_as_given_and_a_clamped_one_new() -> None:
    """No copy per step: the caller's array is what the backend gets and last_sent is; a
    clamped command is the layer's own array (the caller's is left as it was)."""
    rig = _armed()
    u = np.array([1.0, -0.5])
    rig.write(u)
    assert rig.last_sent is u and rig.rig.last_sent is u
    big = np.array([100.0, -0.5])
    rig.write(big)
    assert rig.last_sent is not big and big[0] == 100.0
    np.testing.assert_array_equal(rig.last_sent, [24.0, -0.5])


class _StateRig(_ClockRig):
    """A fake backend whose state the test sets (any shape: read must not assume one)."""

    state: object = np.zeros(4)

    def read(self) -> StateSample:
        return StateSample(seq=0, t=self.t, state=self.state, tau=np.zeros(2))


@pytest.mark.parametrize("state", [np.array([0.0, 0.0, math.nan, 0.0]),
                                   np.array([0.0, math.inf, 0.0, 0.0]),
                                   np.array([2.0, 0.0, 0.0, 0.0]),
                                   np.array([0.0, 2.0, 0.0, 0.0]), np.zeros(5)])
def test_the_inline_envelope_test_of_read_defers_to_violation(state: np.ndarray) -> None:
    """read's per-step test (Envelope.bounds, inline) stops on every state that violation
    refuses, with violation's reason; a new envelope takes effect at once."""
    back = _StateRig()
    rig = SafeRig(back)
    rig.open()
    rig.arm()
    rig.envelope = Envelope(pitch=(-1.0, 1.0), yaw=(-1.0, 1.0), rate=(1.0, 1.0))
    assert rig.envelope.bounds == (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0)
    assert rig.read().flags["armed"] is True                  # at rest: inside
    back.state = state
    if state.size == 4:
        why = rig.envelope.violation(state)
        assert why is not None
        with pytest.raises(EnvelopeBreach, match=re.escape(why)):
            rig.read()
        assert not rig.armed and rig.stop_reason == f"envelope breach: {why}"
    else:                                                     # not four numbers
        with pytest.raises(ValueError):
            rig.read()


def test_a_new_arm_starts_the_host_watchdog_afresh() -> None:
    """The rig clock runs on between sessions (a free-running rig): the deadline of the
    last session's last command must not latch the first read of the next (planted bug:
    ``arm`` kept ``_t_last_write``/``_deadline``; no test failed)."""
    back = _ClockRig()
    rig = SafeRig(back, watchdog_s=0.1)
    rig.open()
    rig.arm()
    rig.read()
    rig.write(np.array([1.0, 1.0]))
    rig.disarm()                       # a normal stop, not a latch
    back.t = 5.0                       # the rig's clock ran on meanwhile
    rig.arm()
    assert rig.read().flags["watchdog"] is False
    rig.write(np.array([2.0, 2.0]))
    np.testing.assert_array_equal(back.sent[-1], [2.0, 2.0])
    back.t = 5.05
    assert rig.read().flags["watchdog"] is False
    back.t = 5.2                       # and it still trips on this session's stall
    assert rig.read().flags["watchdog"] is True


@pytest.mark.parametrize("preset", ["paper", "quanser-heli", "quanser-aero", "quanser-aero2"])
def test_the_default_envelope_is_the_pitch_stops_plus_2_deg_as_documented(preset) -> None:
    """README and docs/hal.md: "the pitch stops ± 2°". Written out here, not through
    ENVELOPE_MARGIN_RAD (planted bug: a margin of 20 deg passed every safety test)."""
    p = load_params(preset)
    two = math.radians(2.0)
    env = SafeRig(SimRig(p)).envelope
    assert env.pitch == pytest.approx((p.pitch_min - two, p.pitch_max + two), abs=1e-12)
    assert Envelope.for_params(p) == env
    for sign, stop in ((1.0, p.pitch_max), (-1.0, p.pitch_min)):
        assert env.contains(stop + sign * math.radians(1.9), 0.0, 0.0, 0.0)
        assert not env.contains(stop + sign * math.radians(2.1), 0.0, 0.0, 0.0)


@pytest.mark.parametrize("i,name", [(0, "pitch"), (1, "yaw"), (2, "rates"), (3, "rates")])
def test_a_huge_state_is_named_in_a_short_message(i, name) -> None:
    """A rig's 1e308 rad used to be printed with its 309 digits in the stop line."""
    env = Envelope(pitch=(-0.5, 0.6), yaw=(-1.0, 2.0), rate=(3.0, 4.0))
    state = [0.0, 0.0, 0.0, 0.0]
    state[i] = 1e308
    why = env.violation(np.array(state))
    assert why is not None and why.startswith(name) and "1e+308" in why and len(why) < 120, why


def test_a_rate_breach_names_both_rates_with_three_decimals() -> None:
    env = Envelope(pitch=(-0.5, 0.6), yaw=(-1.0, 2.0), rate=(3.0, 4.0))
    assert env.violation(np.array([0.0, 0.0, 3.25, -0.125])) == \
        "rates [3.250, -0.125] rad/s beyond [3.0, 4.0]"
    assert env.violation(np.array([0.0, 0.0, 0.5, -4.0625])) == \
        "rates [0.500, -4.062] rad/s beyond [3.0, 4.0]"
