"""The host's checks of every sample it reads while armed (``docs/mavlink.md``, "Stops, on
both sides" and "What the rig applied"): a rig-reported stop raises with its cause; a state
that stopped updating raises :class:`~twin.hal.base.StaleState`; a rig that applies another
voltage than commanded (another full scale than it states) raises
:class:`~twin.hal.base.ProfileMismatch` naming the likely full scale. A mixin of
:class:`~twin.hal.mavlink.host.MavlinkRig`, on its state."""

from __future__ import annotations

import math

import numpy as np

from twin.hal.base import ProfileMismatch, RigStopped, RigWatchdogTripped, StaleState, StateSample
from twin.hal.mavlink.profile import (
    APPLIED_MISMATCH_STEPS,
    APPLIED_TOLERANCE_REL,
    APPLIED_TOLERANCE_V,
    FROZEN_COMMAND_SPAN_V,
    FROZEN_STATE_S,
    FROZEN_TIME_S,
)
from twin.text import counted

__all__ = ["SampleChecks"]


class SampleChecks:
    """Stops, freshness and the applied voltage, per sample."""

    uri: str
    period: float

    # ------------------------------------------------------------------ checks
    def _check_stopped(self, s: StateSample) -> None:
        f = s.flags
        if f.get("rig_armed") and not f.get("rig_watchdog"):
            return
        cause = next((k[len("rig_stop_"):] for k in f if k.startswith("rig_stop_")),
                     "unknown")
        self.armed = False
        self._last_command = None
        if f.get("rig_watchdog") or cause == "watchdog":
            raise RigWatchdogTripped(f"rig {self.uri}: its watchdog zeroed and latched the "
                                     f"outputs at step {s.seq}{self._text_suffix()}")
        what = {"estop": "e-stop (operator)", "disarm": "disarmed by a command",
                "envelope": "its own envelope was left",
                "owner-lost": "it lost this host's heartbeat",
                "twin-failure": "its plant failed",
                "bad-command": "it refused a non-finite or out-of-range command",
                "shutdown": "the rig was shut down"}.get(cause, "unknown cause")
        raise RigStopped(f"rig {self.uri} disarmed at step {s.seq}: {what}"
                         f"{self._text_suffix()}", cause)

    def _check_fresh(self, s: StateSample) -> None:
        """Raise :class:`StaleState` if the samples keep coming but their state does not
        update: their time stands still while the steps advance, or (for a rig that sends
        no time of its own) the measured state stays bit for bit the same while the
        commands move."""
        ft = self._fresh_t
        if ft is None or s.t != ft[0]:
            self._fresh_t = (s.t, s.seq)
        elif (s.seq - ft[1]) * self.period >= FROZEN_TIME_S:
            raise StaleState(
                f"rig {self.uri}: its state stopped updating at step {s.seq}: the sample "
                f"time stayed at {s.t:.4f} s for {counted(s.seq - ft[1], 'step')} (a frozen "
                "sensor or estimator)")
        key = tuple(s.state.tolist())
        fs = self._fresh_state
        span = self._span
        if fs is None or key != fs[0]:
            self._fresh_state = (key, s.seq)
            span[0] = span[2] = math.inf
            span[1] = span[3] = -math.inf
        elif (s.seq - fs[1]) * self.period >= FROZEN_STATE_S:
            moved = max(span[1] - span[0], span[3] - span[2])
            if moved > FROZEN_COMMAND_SPAN_V:
                raise StaleState(
                    f"rig {self.uri}: its state stopped updating at step {s.seq}: the "
                    f"measured state stayed bit for bit the same for "
                    f"{counted(s.seq - fs[1], 'step')} "
                    f"while the commands moved by {moved:.1f} V (a frozen sensor or "
                    "estimator)")

    def _expected_applied(self, u0: float, u1: float) -> tuple[float, float]:
        """What the rig should apply for the command [u0, u1] (V): clamped to the full
        scale (the wire carries V / S in [-1, 1]), then to the voltage limits (the rig's
        own clamp, the same limits: they were negotiated)."""
        l0, l1 = self._applied_limits
        return (max(-l0, min(l0, u0)), max(-l1, min(l1, u1)))

    def _check_applied(self, s: StateSample, amp: tuple[float, float, float, float]) -> None:
        """Raise :class:`ProfileMismatch` once the amplifier command the rig reports has
        disagreed with every command it may be applying (lockstep: the last one; real time:
        any of the last :data:`APPLIED_HISTORY`) for :data:`APPLIED_MISMATCH_STEPS` samples
        in a row: a rig that applies another full scale than it states. A non-finite
        applied voltage (``actuator[0..1]``, the profile's volts after the gear) raises at
        once: no rig applies NaN volts, and a run must not complete on a record of them.
        ``amp``: the sample's amplifier command and applied voltages as Python floats
        ``(amp_p, amp_y, tau_p, tau_y)``, V (taken as the sample was decoded: no call here)."""
        a0, a1, tp, ty = amp
        if not (tp - tp == 0.0 and ty - ty == 0.0):   # NaN for a NaN or an Inf
            raise ProfileMismatch(
                f"rig {self.uri}: it reports a non-finite applied voltage {[tp, ty]} V at "
                f"step {s.seq} (ACTUATOR_OUTPUT_STATUS actuator[0..1] must be finite volts); "
                "docs/mavlink.md, What the rig applied")
        tol_v, rel = APPLIED_TOLERANCE_V, APPLIED_TOLERANCE_REL
        c0, c1 = self._commanded[-1]   # the newest first: what a rig applies, near always
        # |a - c| <= tol_v + rel |c| on each channel, in comparisons (no abs calls)
        t0 = tol_v + rel * (c0 if c0 >= 0.0 else -c0)
        t1 = tol_v + rel * (c1 if c1 >= 0.0 else -c1)
        if -t0 <= a0 - c0 <= t0 and -t1 <= a1 - c1 <= t1:
            if self._mismatch:   # (a NaN or Inf report compares False: a mismatch)
                self._mismatch = 0
                self._mismatch_log.clear()
            return
        cands = self._commanded if not self.lockstep else (self._commanded[-1],)
        best = math.inf
        if math.isfinite(a0) and math.isfinite(a1):   # a non-finite report is a mismatch
            for c0, c1 in cands:
                best = min(best, max(abs(a0 - c0) / (tol_v + rel * abs(c0)),
                                     abs(a1 - c1) / (tol_v + rel * abs(c1))))
        if best <= 1.0:
            self._mismatch = 0
            self._mismatch_log.clear()
            return
        self._mismatch += 1
        self._mismatch_log.append((amp, tuple(cands)))
        if self._mismatch < APPLIED_MISMATCH_STEPS:
            return
        axis_i, lag, ratio = self._likely_scale_ratio()
        a = amp[axis_i]
        hist = cands[-1 - lag] if lag < len(cands) else cands[-1]
        cmd = hist[axis_i]
        axis, name = ("pitch", "yaw")[axis_i], ("H2D_FS_P", "H2D_FS_Y")[axis_i]
        scale = self._scale_pair[axis_i]
        likely = ""
        if ratio is not None:
            likely = (f"; the ratio {ratio:.3g} says its full scale is likely "
                      f"{ratio * scale:.4g} V, not the {scale:g} V it states ({name})")
        raise ProfileMismatch(
            f"rig {self.uri}: it reports {a:.3f} V applied on {axis} for {cmd:.3f} V "
            f"commanded, {counted(self._mismatch, 'sample')} in a row (step {s.seq}){likely}; "
            "docs/mavlink.md, What the rig applied")

    def _likely_scale_ratio(self) -> tuple[int, int, float | None]:
        """(channel, lag, applied/commanded) that best explain the mismatched samples: for
        each channel and each lag of the command history (the rig applies a command sent
        ``lag`` writes before the newest), the least-squares ratio of the reports to those
        commands; the fit with the smallest relative residual wins (lockstep: lag 0)."""
        log_ = self._mismatch_log
        best: tuple[float, int, int, float | None] = (math.inf, 0, 0, None)  # res, i, lag, r
        depth = min(len(c) for _, c in log_)
        for i in (0, 1):
            for lag in range(depth):
                a = np.array([amp[i] for amp, _ in log_])
                c = np.array([cs[-1 - lag][i] for _, cs in log_])
                cc = float(c @ c)
                if not np.all(np.isfinite(a)) or cc <= (10 * APPLIED_TOLERANCE_V) ** 2:
                    continue
                r = float(a @ c) / cc
                if not r > 0 or abs(r - 1.0) <= APPLIED_TOLERANCE_REL:
                    continue   # a channel applied as commanded (at this lag) explains nothing
                res = float(np.sum((a - r * c) ** 2)) / max(float(a @ a), 1e-12)
                if res < best[0]:
                    best = (res, i, lag, r)
        if best[3] is None:   # nothing commanded to speak of: name the worse channel
            amp, cs = log_[-1]
            i = int(abs(amp[1] - cs[-1][1]) > abs(amp[0] - cs[-1][0]))
            return i, 0, None
        return best[1], best[2], best[3]
