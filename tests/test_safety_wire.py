"""No NaN on the wire: a non-finite command never reaches a rig as a voltage, at any layer.

- the codec refuses to frame a non-finite ``HIL_ACTUATOR_CONTROLS``;
- the host (``MavlinkRig``, without the safety layer) raises before encoding one;
- the rig refuses a non-finite or out-of-profile (``|controls| > 1``) command outright: it
  zeroes the outputs, ends the session with the cause ``bad-command``, says so in a
  ``STATUSTEXT`` and in ``ACTUATOR_OUTPUT_STATUS``, and counts it for ``--stats``;
- the host stops on the rig's watchdog latch while the rig still says armed.

Every case runs over real loopback sockets, on both axes and both signs.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from _mavlink_support import ARMED, NONCE, arm, client, controls_frame
from _support import wait_until

from controllers.base import ControlOutput, Reference
from twin.errors import NonFiniteCommand
from twin.hal import RigStopped, SafeRig
from twin.hal.base import RigWatchdogTripped
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.codec import Framer
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import ACTIVE_ARMED, NONCE_CONTROL, STOP_CAUSES, STOP_MASK, STOP_SHIFT
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

AXES = (0, 1)
BAD = (math.nan, math.inf, -math.inf)
BAD_IDS = ("nan", "inf", "-inf")


def _on(axis: int, value: float, other: float = 0.0) -> np.ndarray:
    u = np.full(2, other)
    u[axis] = value
    return u


@pytest.mark.parametrize("bad", BAD, ids=BAD_IDS)
@pytest.mark.parametrize("index", [0, 1, 4, NONCE_CONTROL])
def test_the_codec_refuses_to_frame_non_finite_controls(index: int, bad: float) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    framer = Framer(mav)
    controls = [0.0] * 16
    controls[NONCE_CONTROL] = float(NONCE)
    seq = mav.seq
    framer.hil_actuator_controls(1000, controls, ARMED, 0)     # finite: framed
    controls[index] = bad
    with pytest.raises(NonFiniteCommand, match=r"controls\[" + str(index)):
        framer.hil_actuator_controls(1000, controls, ARMED, 0)
    assert mav.seq == (seq + 1) & 0xFF                          # nothing was framed
    controls[index] = 1e38                                      # huge but finite: framed
    controls[1 - index if index < 2 else 0] = 1e38
    framer.hil_actuator_controls(1000, controls, ARMED, 0)


@pytest.mark.network
@pytest.mark.parametrize("bad", BAD, ids=BAD_IDS)
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
@pytest.mark.parametrize("lockstep", [True, False], ids=("lockstep", "free"))
def test_the_host_raises_before_encoding_a_non_finite_command(lockstep, axis, bad) -> None:
    """``MavlinkRig`` alone (no safety layer): the NaN is not sent, the rig never sees it,
    and no voltage it applied was ever non-finite or full scale."""
    plant = load_params("quanser-heli")
    # free-running: a watchdog far beyond a loaded machine's stalls (not what is tested)
    with serve_in_thread(plant, lockstep=lockstep, watchdog_s=5.0) as server:
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        host.open()
        host.arm()
        try:
            host.read()
            host.write(_on(axis, 2.0))
            host.read()
            sent = host.quality.commands
            with pytest.raises(NonFiniteCommand, match="not sent"):
                host.write(_on(axis, bad, other=1.0))
            assert host.quality.commands == sent
            time.sleep(0.05)
            assert "non-finite controls" not in server.stats.ignored
            assert np.all(np.isfinite(server.applied))
            assert np.abs(server.applied).max() <= 2.0
        finally:
            host.close()


class _NaNAfter:
    """A controller that turns non-finite on one axis after a few steps (a bug of its own
    that its checks missed)."""

    name = "nan-after"

    def __init__(self, axis: int, bad: float) -> None:
        self.axis, self.bad, self.k = axis, bad, 0

    def reset(self) -> None:
        self.k = 0

    def describe(self) -> dict[str, object]:
        return {}

    def compute(self, t, x, ref) -> ControlOutput:
        self.k += 1
        return ControlOutput(u_d=_on(self.axis, self.bad if self.k > 20 else 1.0))


@pytest.mark.network
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_a_closed_loop_on_the_bare_host_stops_on_a_nan_and_the_rig_never_applies_it(
        axis) -> None:
    plant = load_params("paper")            # no voltage limits: NaN would become +-256 V
    applied = []
    with serve_in_thread(plant, lockstep=True) as server:
        step = server._step

        def spy(volts: np.ndarray) -> None:
            applied.append(np.array(volts, dtype=float))
            step(volts)

        server._step = spy
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        result = run_closed_loop(_NaNAfter(axis, math.nan), host,
                                 lambda t: Reference.constant([0.0, 0.0]), 0.1)
    assert result.stopped_early and isinstance(result.error, NonFiniteCommand), \
        result.stop_reason
    a = np.array(applied)
    assert 0 < len(a) <= 20 and np.all(np.isfinite(a)) and np.abs(a).max() <= 1.0, a


def _status(c, seen: list) -> tuple[list[str], int | None]:
    """STATUSTEXTs and the last ACTUATOR_OUTPUT_STATUS.active seen so far by ``c``."""
    seen.extend(m for m, _ in c.poll(0.02))
    texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    aos = [m.active for m in seen if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
    return texts, aos[-1] if aos else None


_REFUSED = [(math.nan, "non-finite controls"), (math.inf, "non-finite controls"),
            (-math.inf, "non-finite controls"), (1.5, "controls beyond full scale"),
            (-1.5, "controls beyond full scale")]


@pytest.mark.network
@pytest.mark.parametrize("value, reason", _REFUSED, ids=("nan", "inf", "-inf", "+1.5", "-1.5"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
@pytest.mark.parametrize("lockstep", [True, False], ids=("lockstep", "free"))
def test_the_rig_zeroes_and_reports_a_non_finite_or_out_of_profile_command(
        lockstep, axis, value, reason) -> None:
    flags = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0
    with serve_in_thread("quanser-heli", lockstep=lockstep, watchdog_s=5.0) as server:
        c = client(server.address[1])
        seen: list = []
        assert arm(c, seen=seen)[0] == mavlink2.MAV_RESULT_ACCEPTED
        c.send_raw(controls_frame(c, _on(axis, 0.5), step=0, flags=flags))  # live: 12/7.5 V
        # lockstep: the step is counted once it has run (``applied`` is set before it runs)
        assert wait_until(lambda: server.applied[axis] != 0.0
                          and (not lockstep or server.stats.steps == 1), 5.0)
        steps = server.twin.steps
        # pymavlink's own encoder: a host other than ours, that frames whatever it is given
        c.send_raw(controls_frame(c, _on(axis, value, other=0.25), step=steps, flags=flags))
        assert wait_until(lambda: not server.armed, 5.0)
        assert server.stop_cause == "bad-command" and server.armed is False
        assert server.applied.shape == server.command.shape == (2,)
        assert np.all(server.applied == 0.0) and np.all(server.command == 0.0)
        if lockstep:
            assert server.twin.steps == steps              # the refused command never ran
        report = server.report()
        assert report["ignored"].get(reason) == 1
        assert report["stops"][-1]["cause"] == "bad-command"
        assert report["stops"][-1]["run_time_s"] >= 0.0
        assert wait_until(lambda: any("bad-command" in t for t in _status(c, seen)[0]), 5.0)
        _, active = _status(c, seen)
        assert active is not None and not active & ACTIVE_ARMED
        assert STOP_CAUSES[(active >> STOP_SHIFT) & STOP_MASK] == "bad-command"
        c.close()


@pytest.mark.network
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=("pos", "neg"))
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_full_scale_on_each_axis_and_sign_is_in_profile(axis, sign) -> None:
    """Exactly +-1 is the profile's edge: applied as +-S, the session stays open."""
    with serve_in_thread("quanser-heli", lockstep=True) as server:
        c = client(server.address[1])
        assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
        c.send_raw(controls_frame(c, _on(axis, sign, other=-sign), step=0))
        assert wait_until(lambda: server.stats.steps == 1, 5.0)
        want = _on(axis, sign * server.scale[axis], other=-sign * server.scale[1 - axis])
        np.testing.assert_array_equal(server.applied, want)
        assert server.armed and server.stop_cause == "none"
        c.close()


@pytest.mark.network
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_non_finite_exact_volts_on_either_channel_are_refused(axis) -> None:
    """The exact-volts supplement (controls[2..7]) with NaN on one channel: refused outright,
    though controls[0..1] are fine."""
    from _mavlink_support import FLAG_EXACT

    with serve_in_thread("quanser-heli", lockstep=True) as server:
        c = client(server.address[1])
        assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
        extra = [(2, 12.0), (3, 7.5), (2 + axis, math.nan)]        # hi parts of [Vp, Vy]
        c.send_raw(controls_frame(c, (0.5, 0.5), step=0, flags=FLAG_EXACT, extra=extra))
        assert wait_until(lambda: not server.armed, 5.0)
        assert server.stop_cause == "bad-command" and np.all(server.applied == 0.0)
        assert server.stats.ignored.get("non-finite exact volts") == 1
        assert server.twin.steps == 0
        c.close()


@pytest.mark.network
@pytest.mark.parametrize("axis", AXES, ids=("pitch", "yaw"))
def test_the_exact_volts_are_judged_and_clamped_per_channel(axis) -> None:
    """The supplement off by 1 V on one channel only is garbage (the standard field is
    applied); just past full scale on one channel only, it is clamped there and counted,
    once per command."""
    from _mavlink_support import FLAG_EXACT

    with serve_in_thread("quanser-heli", lockstep=True) as server:
        c = client(server.address[1])
        assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
        S = server.scale
        exact = [0.5 * S[0], 0.5 * S[1]]
        exact[axis] += 1.0                                    # 1 V off on this channel
        c.send_raw(controls_frame(c, (0.5, 0.5), step=0, flags=FLAG_EXACT,
                                  extra=[(2, exact[0]), (3, exact[1])]))
        assert wait_until(lambda: server.stats.steps == 1, 5.0)
        assert server.stats.ignored.get("inconsistent exact volts") == 1
        np.testing.assert_array_equal(server.applied, [0.5 * S[0], 0.5 * S[1]])
        lo = 1e-6 * S[axis] / 2                               # within the tolerance
        for k in (1, 2):
            hi = [0.5 * S[0], 0.5 * S[1]]
            hi[axis] = S[axis]
            extra = [(2, hi[0]), (3, hi[1]), (4 + axis, lo)]  # S + lo on this channel
            ctl = [0.5, 0.5]
            ctl[axis] = 1.0
            c.send_raw(controls_frame(c, ctl, step=k, flags=FLAG_EXACT, extra=extra))
            assert wait_until(lambda k=k: server.stats.steps == k + 1, 5.0)
            assert server.stats.clamped == k
            assert server.applied[axis] == S[axis] and server.armed
        assert server.stats.ignored.get("inconsistent exact volts") == 1
        c.close()


@pytest.mark.network
def test_the_host_names_the_rigs_refusal_of_a_bad_command() -> None:
    """The host's run stops with RigStopped('bad-command') when the rig refuses a command
    the host did send (here, 1.5 forged into the host's controls[0] by its framer)."""

    class Forging(Framer):
        def hil_actuator_controls(self, time_usec, controls, mode, flags):
            controls = [1.5, *controls[1:]]
            return super().hil_actuator_controls(time_usec, controls, mode, flags)

        def command(self, time_usec, flags, controls, nonce, mode):
            # the host's hot path frames its command here (5cec279), not through
            # hil_actuator_controls: forge it in both
            return super().command(time_usec, flags, (1.5, *controls[1:]), nonce, mode)

    plant = load_params("quanser-heli")
    with serve_in_thread(plant, lockstep=True) as server:
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        host.open()
        host.arm()
        try:
            host.read()
            forging = Forging(host.conn.mav)
            host.conn.framer = lambda: forging
            host.write(np.array([5.0, 0.0]))
            with pytest.raises(RigStopped, match="refused a non-finite or out-of-range") as e:
                host.read()
            assert e.value.cause == "bad-command"
        finally:
            host.close()
    assert np.all(server.applied == 0.0)


@pytest.mark.parametrize("value, nonce", [(1.0, 1), (float((1 << 24) - 1), (1 << 24) - 1),
                                          (0.0, 0), (0.999, 0), (float(1 << 24), 0),
                                          (2.5, 0), (-3.0, 0), (math.nan, 0), (math.inf, 0)])
def test_the_session_nonce_is_an_integer_in_its_range_or_none(value, nonce) -> None:
    from twin.hal.mavlink.session import session_nonce

    assert session_nonce(value) == nonce


@pytest.mark.network
def test_a_non_finite_arm_nonce_is_refused_and_the_rig_keeps_serving() -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        c = client(server.address[1])
        for nonce in (math.nan, math.inf, -math.inf, 1e30, 0.5):
            assert arm(c, nonce=nonce)[0] == mavlink2.MAV_RESULT_DENIED
            assert arm(c, 0.0, nonce=nonce)[0] == mavlink2.MAV_RESULT_ACCEPTED  # disarm
        assert not server.armed and server.stats.ignored["arm without a session nonce"] == 5
        assert arm(c)[0] == mavlink2.MAV_RESULT_ACCEPTED
        c.close()


@pytest.mark.network
def test_the_host_stops_on_the_rigs_watchdog_latch_while_it_still_says_armed() -> None:
    """Free-running: the host stalls past the rig's 50 ms watchdog. The rig latches its
    outputs at zero and keeps the session (armed, latched): the host must stop, not run
    on as "completed"."""
    plant = load_params("quanser-heli")
    with serve_in_thread(plant, lockstep=False) as server:
        rig = SafeRig(MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant),
                      watchdog_s=None)
        rig.open()
        rig.arm()
        try:
            with pytest.raises(RigWatchdogTripped):   # (a loaded machine may stall sooner)
                for _ in range(5):
                    rig.read()
                    rig.write(np.array([1.0, 0.0]))
                time.sleep(0.3)                               # the host loop stalls
                assert wait_until(lambda: server.watchdog_latched, 5.0) and server.armed
                for _ in range(500):
                    rig.read()
            assert server.watchdog_latched and not rig.rig.armed   # the host stopped
        finally:
            rig.close()
        assert np.all(server.applied == 0.0)
