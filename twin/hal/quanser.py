"""``quanser:`` backend: a Quanser rig (AERO, AERO 2, 2-DOF Helicopter) over Quanser's HIL API.

It drives the board through ``quanser.hardware.HIL`` (the Quanser SDK's Python API),
imported only when the rig is opened, the way Quanser's public examples use it
(``quanser/quanser_sdk_examples`` ``python/hardware/``: ``HIL.open``,
``set_encoder_counts``, ``task_create_*reader``, ``task_start`` on
``Clock.HARDWARE_CLOCK_0``, ``task_read``, ``write_analog``, ``write_digital``,
``write_other``, the ``watchdog_*`` calls). The wiring of each rig is a
:class:`~twin.hal.quanser_maps.QuanserMap`.

Lifecycle, on the board:

- **open**: the board is opened, every output zeroed and the motor enables off, the LED
  shows "open"; the encoders are zeroed, the rig being at its rest pose (the map's rest
  offset is added to every angle); a reader task starts on the hardware clock at the
  preset's control rate. Nothing moves.
- **arm**: the board's own watchdog is armed first (analog outputs to 0 V and the enables
  off on expiry, ``watchdog_set_*_expiration_state``, then ``watchdog_start``), then the
  enables go on and the LED shows "armed".
- **read**: blocks in ``task_read`` until the board's clock delivers the next sample (the
  loop's period comes from the hardware clock, never from ``time.sleep``); reloads the
  watchdog; turns counts into angles, finite-difference rates (through the preset's rate
  filter, as the twin's encoders do) and tachometer counts into rotor speeds.
- **write**: motor volts -> DAC volts through the amplifier gain and polarity, clipped to
  the DAC range, ``write_analog``.
- **disarm / close**: outputs zeroed, enables off, watchdog stopped, LED "open"; close
  stops the task and releases the board.

Faults end in zeroed outputs and a recorded :attr:`QuanserRig.stop_reason`: the board's
watchdog expired (a stalled host: :class:`~twin.hal.base.RigWatchdogTripped`), an encoder
read that no rig can produce (:class:`~twin.hal.base.RigStopped` ``encoder``), a failed
read or write (``read-error`` / ``write-error``). A board that does not open is a
:class:`~twin.hal.base.LinkLost` naming the URI; a missing SDK is a
:class:`~twin.hal.base.RigError` with the install instructions (:data:`INSTALL_HINT`).

Timing notes: one reader task paces the loop and the outputs are written immediately after
the control law, as Quanser's own control examples do (``qube_servo2_usb_control_example``,
``position_control_example``); a writer task would add a buffer's latency. The sample time
is ``samples read x period`` on the board's clock.
"""

from __future__ import annotations

import importlib
import logging
import math
from typing import Any

import numpy as np

from twin.hal.base import (
    LinkLost,
    NotArmed,
    RigBase,
    RigError,
    RigStopped,
    RigWatchdogTripped,
    StateSample,
)
from twin.hal.quanser_maps import LED_STATES, QuanserMap
from twin.plant.equations import rate_filter_gain
from twin.plant.params import HeliParams
from twin.plant.sensor import filtered_rate

__all__ = ["QuanserRig", "INSTALL_HINT", "MAX_RATE_RAD_S"]

log = logging.getLogger(__name__)

#: What to install when ``quanser.hardware`` is missing, and where it comes from.
INSTALL_HINT = (
    "the quanser: backend needs Quanser's HIL Python API, the module quanser.hardware of "
    "the Quanser SDK, which is not installed in this Python. Install the Quanser SDK (Linux: "
    "https://github.com/quanser/quanser_sdk_linux, 'sudo apt-get install quanser-sdk' after "
    "its configure_repo.sh; Windows: https://github.com/quanser/quanser_sdk_win64), then its "
    "Python packages into this environment as "
    "https://docs.quanser.com/quarc/documentation/python/installation.html describes "
    "(python -m pip install the quanser_* wheels the SDK ships). QUARC installs the same "
    "API. Check with: python -c \"from quanser.hardware import HIL\"")

#: An encoder step that implies a rate above this is garbage, not motion, rad/s (the rigs'
#: beams and yaw frames turn at a few rad/s; a slipped or unplugged encoder jumps).
MAX_RATE_RAD_S = 100.0
#: Reader task buffer, s of samples (Quanser's examples use 0.1 s of samples).
_BUFFER_S = 0.1


def _hardware() -> Any:
    try:
        return importlib.import_module("quanser.hardware")
    except ImportError:
        raise RigError(INSTALL_HINT) from None


def _message(exc: BaseException) -> str:
    get = getattr(exc, "get_error_message", None)
    try:
        return str(get()) if callable(get) else str(exc)
    except Exception:  # noqa: BLE001  last resort: a broken SDK error object (its message
        return repr(exc)  # call may raise anything) must not hide the original failure


class QuanserRig(RigBase):
    """A Quanser rig on its HIL board; implements :class:`~twin.hal.base.Rig`.

    Parameters
    ----------
    uri
        The URI it was opened by (named in every error).
    qmap
        The rig's wiring.
    params
        The rig's parameter set (rate, limits, rest pose, rate filter).
    identifier
        The HIL board identifier (``"0"``).
    watchdog_s
        The board's hardware watchdog timeout, s (QUARC's examples use 0.1 s).

    Attributes
    ----------
    stop_reason
        Why the backend zeroed its outputs on its own (None while running normally).
    rotor_speed
        The last tachometer reading [main, tail], rad/s (NaN without tachometers); every
        sample carries it too (``StateSample.rotor_speed``, None without tachometers).
    """

    #: The board's clock paces the samples (a reader task): a slow host misses them.
    lockstep = False

    def __init__(self, uri: str, qmap: QuanserMap, params: HeliParams, *,
                 identifier: str = "0", watchdog_s: float = 0.1) -> None:
        self.uri = uri
        self.qmap = qmap
        self.params = params
        self.period = params.control_period
        self.identifier = identifier
        self.watchdog_s = float(watchdog_s)
        self.rest = (np.array(qmap.rest_pose, dtype=float) if qmap.rest_pose is not None
                     else np.array([params.rest_pitch, 0.0]))
        self.stop_reason: str | None = None
        self.rotor_speed = np.full(2, np.nan)
        self.armed = False
        self.is_open = False
        self._hw: Any = None
        self._card: Any = None
        self._task: Any = None
        self._seq = 0
        self._tau = np.zeros(2)
        self._rate_gain = rate_filter_gain(params, self.period)
        self._prev: tuple[float, float] | None = None
        self._rates = (0.0, 0.0)
        q = qmap.quanta
        self._scale = (qmap.encoder_signs[0] * q[0], qmap.encoder_signs[1] * q[1])
        self._max_step = MAX_RATE_RAD_S * self.period
        self._enc = np.array(qmap.encoder_channels, dtype=np.uint32)
        self._ao = np.array(qmap.analog_channels, dtype=np.uint32)
        self._do = np.array(qmap.enable_channels, dtype=np.uint32)
        self._tach = np.array(qmap.tach_channels, dtype=np.uint32)
        self._led = np.array(qmap.led_channels, dtype=np.uint32)
        self._counts = np.zeros(2, dtype=np.int32)
        self._other = np.zeros(len(self._tach), dtype=np.float64)
        self._dac = np.zeros(2, dtype=np.float64)
        self._dac_per_volt = (qmap.voltage_signs[0] / qmap.amplifier_gain[0],
                              qmap.voltage_signs[1] / qmap.amplifier_gain[1])

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Open the board, zero the outputs and the encoders, start the reader task.

        Raises
        ------
        RigError
            The Quanser SDK is missing (:data:`INSTALL_HINT`).
        LinkLost
            The board did not open or refused the set-up (the message names the URI).
        """
        hw = _hardware()
        self._hw = hw
        self.stop_reason = None
        self.armed = False
        qm = self.qmap
        try:
            card = hw.HIL()
            card.open(qm.board_type, self.identifier)
        except hw.HILError as exc:
            raise LinkLost(f"quanser board {qm.board_type} {self.identifier!r} of {self.uri} "
                           f"did not open: {_message(exc)}") from None
        self._card = card
        try:
            self._zero_outputs()
            self._set_led("open")
            card.set_encoder_counts(self._enc, 2, np.zeros(2, dtype=np.int32))
            n_buf = max(2, int(round(_BUFFER_S / self.period)))
            if len(self._tach):
                self._task = card.task_create_reader(
                    n_buf, None, 0, self._enc, 2, None, 0, self._tach, len(self._tach))
            else:
                self._task = card.task_create_encoder_reader(n_buf, self._enc, 2)
            card.task_start(self._task, hw.Clock.HARDWARE_CLOCK_0, 1.0 / self.period,
                            hw.HIL.INFINITE)
        except hw.HILError as exc:
            self._release()
            raise LinkLost(f"quanser board {qm.board_type} of {self.uri}: set-up failed: "
                           f"{_message(exc)}") from None
        self._seq = -1
        self._prev = None
        self._rates = (0.0, 0.0)
        self._tau = np.zeros(2)
        self.is_open = True
        log.info("opened %s (%s %s), encoders zeroed at the rest pose %s rad", self.uri,
                 qm.board_type, self.identifier, self.rest.tolist())

    def arm(self) -> None:
        """Arm the board's watchdog (0 V, enables off on expiry), then enable the motors."""
        self._require_open()
        hw, card = self._hw, self._card
        try:
            card.watchdog_clear()
        except hw.HILError:
            pass  # nothing to clear (QUARC's HIL Initialize ignores this error too)
        try:
            card.watchdog_set_analog_expiration_state(self._ao, 2, np.zeros(2))
            if len(self._do):
                state = _digital_state(hw, self.qmap.enable_expiry)
                card.watchdog_set_digital_expiration_state(
                    self._do, len(self._do), np.array([state] * len(self._do)))
            card.watchdog_start(self.watchdog_s)
            if len(self._do):
                card.write_digital(self._do, len(self._do), np.ones(len(self._do), np.int8))
        except hw.HILError as exc:
            self._fault(f"arming failed: {_message(exc)}")
            raise RigStopped(f"{self.uri}: arming failed: {_message(exc)}",
                             "write-error") from None
        self.armed = True
        self._set_led("armed")

    def read(self) -> StateSample:
        """The next sample of the board's clock (blocks until it is due).

        Raises
        ------
        RigWatchdogTripped
            The board's watchdog expired (the host stalled); outputs are at 0 V.
        RigStopped
            A read failed (``read-error``) or an encoder jumped further than any rig moves
            in one period (``encoder``); outputs are zeroed.
        """
        self._require_open()
        hw, card = self._hw, self._card
        try:
            if len(self._tach):
                got = card.task_read(self._task, 1, None, self._counts, None, self._other)
            else:
                got = card.task_read_encoder(self._task, 1, self._counts)
            if got is not None and got < 1:
                raise hw.HILError(-1)
            expired = False
            if self.armed:
                expired = not card.watchdog_reload()
        except hw.HILError as exc:
            why = f"reading the board failed: {_message(exc)}"
            self._fault(why)
            raise RigStopped(f"{self.uri}: {why}", "read-error") from None
        self._seq += 1
        if expired:
            why = (f"the board's watchdog expired: no reload for more than "
                   f"{1e3 * self.watchdog_s:.0f} ms (host stalled); outputs at 0 V")
            self._fault(why, board_zeroed=True)
            raise RigWatchdogTripped(f"{self.uri}: {why}")
        c0, c1 = (int(v) for v in self._counts)
        s0, s1 = self._scale
        theta = c0 * s0 + float(self.rest[0])
        psi = c1 * s1 + float(self.rest[1])
        prev = self._prev
        if prev is not None and self.stop_reason is None and (abs(theta - prev[0]) > self._max_step
                                 or abs(psi - prev[1]) > self._max_step):
            why = (f"implausible encoder reading (counts {c0}, {c1}: a step of "
                   f"{theta - prev[0]:.3f}, {psi - prev[1]:.3f} rad in one period, beyond "
                   f"{MAX_RATE_RAD_S:g} rad/s)")
            self._fault(why)
            raise RigStopped(f"{self.uri}: {why}", "encoder")
        if prev is None:
            rates = (0.0, 0.0)
        else:
            a, dt = self._rate_gain, self.period
            r0, r1 = self._rates
            rates = (filtered_rate(r0, theta, prev[0], a, dt),
                     filtered_rate(r1, psi, prev[1], a, dt))
        self._prev, self._rates = (theta, psi), rates
        if len(self._tach):
            k = 2.0 * math.pi / self.qmap.tach_counts_per_rev
            # the motors' own encoders, as Quanser's pal aero2.py reads them (no sign): a
            # rotor spinning backwards for a positive command is a reversed motor
            self.rotor_speed = np.array([self._other[0] * k, self._other[1] * k])
        state = np.array((theta, psi, rates[0], rates[1]))
        rotor = self.rotor_speed.copy() if len(self._tach) else None
        return StateSample(self._seq, self._seq * self.period, state, self._tau.copy(), None,
                           {"armed": self.armed}, rotor)

    def write(self, u_d: np.ndarray) -> None:
        """Send motor voltages [Vp, Vy] (V) to the DACs (through the amplifier gain).

        Raises
        ------
        RigStopped
            The board refused the write (``write-error``); outputs are zeroed.
        """
        self._require_open()
        if not self.armed:
            raise NotArmed(f"{self.uri}: write() before arm(): no voltage is applied")
        u0, u1 = float(u_d[0]), float(u_d[1])
        lim = self.qmap.dac_limit
        k0, k1 = self._dac_per_volt
        d0 = min(lim, max(-lim, u0 * k0))
        d1 = min(lim, max(-lim, u1 * k1))
        self._dac[0], self._dac[1] = d0, d1
        try:
            self._card.write_analog(self._ao, 2, self._dac)
        except self._hw.HILError as exc:
            why = f"writing the motor voltages failed: {_message(exc)}"
            self._fault(why)
            raise RigStopped(f"{self.uri}: {why}", "write-error") from None
        self._tau = self.last_sent = np.array((d0 / k0, d1 / k1))

    def disarm(self) -> None:
        """Zero the outputs, disable the motors, stop the watchdog (never raises)."""
        was = self.armed
        self.armed = False
        if self._card is None:
            return
        self._zero_outputs()
        if was:
            try:
                self._card.watchdog_stop()
            except self._hw.HILError as exc:
                log.warning("%s: stopping the watchdog failed: %s", self.uri, _message(exc))
        self._set_led("fault" if self.stop_reason else "open")

    def close(self) -> None:
        """Disarm, stop the reader task and release the board (never raises)."""
        self.disarm()
        self._release()
        self.is_open = False

    # ------------------------------------------------------------------ internals
    def _require_open(self) -> None:
        if self._card is None:
            raise RigError(f"{self.uri}: the rig is not open")

    def _zero_outputs(self) -> None:
        """0 V on both motors, then the enables off; each attempted even if one fails."""
        card, hw = self._card, self._hw
        self._tau = np.zeros(2)
        try:
            card.write_analog(self._ao, 2, np.zeros(2))
        except hw.HILError as exc:
            log.error("%s: zeroing the analog outputs failed: %s", self.uri, _message(exc))
        if len(self._do):
            try:
                card.write_digital(self._do, len(self._do), np.zeros(len(self._do), np.int8))
            except hw.HILError as exc:
                log.error("%s: disabling the motors failed: %s", self.uri, _message(exc))

    def _set_led(self, state: str) -> None:
        if not len(self._led) or self._card is None:
            return
        try:
            self._card.write_other(self._led, len(self._led), np.array(LED_STATES[state]))
        except self._hw.HILError as exc:
            log.info("%s: LED not set: %s", self.uri, _message(exc))

    def _fault(self, why: str, *, board_zeroed: bool = False) -> None:
        """Record the (first) stop reason, zero the outputs, show the fault.

        The watchdog is left running: if the zeroing writes fail too, it expires and the
        board zeroes the outputs itself. After an expiry the board has zeroed them and
        refuses writes until ``watchdog_clear`` (done at the next arm).
        """
        if self.stop_reason is None:
            self.stop_reason = why
        log.error("%s: stopping: %s", self.uri, why)
        self.armed = False
        if board_zeroed:
            self._tau = np.zeros(2)
        else:
            self._zero_outputs()
        self._set_led("fault")

    def _release(self) -> None:
        card, hw = self._card, self._hw
        if card is None:
            return
        if self._task is not None:
            for action in (card.task_stop, card.task_delete):
                try:
                    action(self._task)
                except hw.HILError as exc:
                    log.warning("%s: %s failed: %s", self.uri, action.__name__, _message(exc))
            self._task = None
        try:
            card.close()
        except hw.HILError as exc:
            log.warning("%s: closing the board failed: %s", self.uri, _message(exc))
        self._card = None


def _digital_state(hw: Any, name: str) -> Any:
    """``DigitalState.LOW`` / ``TRISTATE`` of the SDK (0 / 2 where the enum is absent)."""
    enum = getattr(hw, "DigitalState", None)
    if enum is None:
        try:
            enum = importlib.import_module("quanser.hardware.enumerations").DigitalState
        except (ImportError, AttributeError):
            return {"low": 0, "tristate": 2}[name]
    return getattr(enum, name.upper())
