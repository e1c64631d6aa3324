"""Negotiation (``docs/mavlink.md``, "Negotiation"), both sides: the rig states its
profile (``PARAM_VALUE`` on ``PARAM_REQUEST_LIST`` or ``PARAM_REQUEST_READ``), the host
compares it with its own parameters as float32 and refuses a mismatch, or a real-time rate
its link cannot carry. Mixins of :class:`~twin.hal.mavlink.server.RigServer` and
:class:`~twin.hal.mavlink.host.MavlinkRig`, on their state."""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.hal.base import ProfileMismatch
from twin.hal.mavlink.codec import DFA_FLOATS, SIGNATURE_LEN
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import (
    EXACT_DOUBLES,
    EXACT_STATE_NAME,
    PROFILE_PARAMS,
    PROFILE_VERSION,
    link_capacity_bps,
)
from twin.hal.mavlink.transports import Address

__all__ = ["ProfileStatement", "ProfileCheck"]


class ProfileStatement:
    """The rig's side: its profile, as ``PARAM_VALUE`` messages."""

    conn: Any
    params: Any

    def _send_profile(self, msg: Any, addr: Address) -> None:
        values = self._profile_values()
        names = list(values)
        if msg.get_type() == "PARAM_REQUEST_READ":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            pid = pid.rstrip("\x00")
            idx = msg.param_index
            names = [pid] if pid in values else ([names[idx]] if 0 <= idx < len(names) else [])
        out = [self.conn.mav.param_value_encode(
            n.encode(), float(values[n]), mavlink2.MAV_PARAM_TYPE_REAL32, len(values),
            list(values).index(n)) for n in names]
        if out:
            self._emit(self.conn.pack(out), addr)

    def _profile_values(self) -> dict[str, float]:
        p = self.params
        return dict(zip(PROFILE_PARAMS, (
            PROFILE_VERSION, self.period, self.scale[0], self.scale[-1], self.limits[0],
            self.limits[-1], p.pitch_min, p.pitch_max), strict=True))


class ProfileCheck:
    """The host's side: the rig's stated profile against ``params``, and the bandwidth of
    its real-time stream."""

    conn: Any
    params: Any

    def _check_profile(self) -> None:
        p = self.params
        f32 = np.float32
        mine = dict(zip(PROFILE_PARAMS, (
            PROFILE_VERSION, self.period, self.scale[0], self.scale[-1],
            p.voltage_limits[0], p.voltage_limits[-1], p.pitch_min, p.pitch_max),
            strict=True))
        what = {"H2D_PROFILE": "profile version", "H2D_PERIOD": "control period, s",
                "H2D_FS_P": "full scale of controls[0], V", "H2D_FS_Y":
                "full scale of controls[1], V", "H2D_VLIM_P": "pitch voltage limit, V",
                "H2D_VLIM_Y": "yaw voltage limit, V", "H2D_PITCH_MIN": "pitch stop, rad",
                "H2D_PITCH_MAX": "pitch stop, rad"}
        bad = [f"{k} = {self.profile[k]:g} on the rig, {float(f32(v)):g} here ({what[k]})"
               for k, v in mine.items() if f32(self.profile[k]) != f32(v)]
        if bad:
            raise ProfileMismatch(f"rig {self.uri} does not match --params {p.name}: "
                                  + "; ".join(bad))
        if not self.lockstep:
            need = self.sample_bits() / self.period
            have = link_capacity_bps(self.conn.spec.kind, self.conn.spec.baud)
            if need > have:
                raise ProfileMismatch(
                    f"rig {self.uri}: the real-time stream needs {need / 1e3:.0f} kbit/s at "
                    f"{1 / self.period:g} Hz, the link carries {have / 1e3:.0f} kbit/s "
                    "(raise the baud rate or lower the control rate)")

    def sample_bits(self) -> int:
        """Bits of one state sample on the wire, rig -> host: the profile's messages with
        typical (non-zero) content packed as MAVLink 2 frames (zero-trimmed payloads), plus
        the signature when signed."""
        mav = mavlink2.MAVLink(None)
        msgs = [mav.hil_state_quaternion_encode(1, (0.9, 0.1, 0.2, 0.3), 1, 1, 1, 0, 0, 0, 0,
                                                0, 0, 0, 0, 0, 0, 0),
                mav.actuator_output_status_encode(1, 3, [1.0] * 4 + [0.0] * 28)]
        if self.exact:
            msgs.append(mav.debug_float_array_encode(1, EXACT_STATE_NAME.encode(), 1,
                                                     [1.0] * (3 * EXACT_DOUBLES)
                                                     + [0.0] * (DFA_FLOATS - 3 * EXACT_DOUBLES)))
        sig = SIGNATURE_LEN if self.conn is not None and self.conn.signed else 0
        return 8 * sum(len(m.pack(mav)) + sig for m in msgs)
