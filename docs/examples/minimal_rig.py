"""A minimal rig that speaks the heli2dof MAVLink profile (docs/mavlink.md), for firmware
authors: pymavlink and the standard library only, no import of heli2dof.

The plant is a stand-in, not the helicopter: two damped double integrators (pitch, yaw)
driven by the applied voltages. What matters here is the protocol, written from the
profile document alone:

- HEARTBEAT at 1 Hz with ``custom_mode`` bit 0 when in lockstep (and no H2D_X64: bit 1 off);
- the profile as PARAM_VALUE on PARAM_REQUEST_LIST (period, full scale, limits, stops);
- arm/disarm with COMMAND_LONG 400: the session belongs to the arming endpoint, its ids and
  the nonce in ``param2``, echoed in COMMAND_ACK ``result_param2``; anyone else is DENIED
  with ``progress`` = 1 and a STATUSTEXT;
- HIL_ACTUATOR_CONTROLS: only from the owner with the session nonce in ``controls[15]``;
  clamp to [-1, 1], times the full scale, then the voltage limit;
- lockstep: step once for the command of the current step number, answer a repeat of the
  last step from the cached answer, ignore every other step number;
- a disarmed host's COMMAND_LONG 512 (MAV_CMD_REQUEST_MESSAGE, ``param1`` = 115): ACK and
  one sample of the current state (lockstep: without stepping), to anyone while disarmed,
  to the owner only while armed (a bring-up reads the encoders at rest before it arms);
- one state sample per step, in one datagram: ACTUATOR_OUTPUT_STATUS (applied volts, armed
  and stop-cause bits), then HIL_STATE_QUATERNION (attitude quaternion, body rates);
- free-running: a 50 ms watchdog that zeroes and latches the outputs.

Run it, then drive it with the host::

    python docs/examples/minimal_rig.py --listen 127.0.0.1:14570 --lockstep
    heli2dof simulate --rig udpout:127.0.0.1:14570 --controller pid --duration 5

With ``--port 0`` the kernel picks the port; the first line on stdout says which.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
HIL_STATE_QUATERNION = 115
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
ACTIVE_ARMED, ACTIVE_WATCHDOG = 1 << 31, 1 << 30
STOP_SHIFT = 24
STOP_DISARM, STOP_WATCHDOG, STOP_OWNER_LOST = 1, 3, 5
DENY_IN_USE = 1
NONCE_CONTROL = 15
HEARTBEAT_LOSS_S = 3.5


class StandInPlant:
    """theta'' = b V_p - d theta', psi'' = b V_y - d psi' (semi-implicit Euler)."""

    def __init__(self, period: float) -> None:
        self.T = period
        self.x = [0.0, 0.0, 0.0, 0.0]   # theta, psi, theta_dot, psi_dot
        self.steps = 0

    def step(self, vp: float, vy: float) -> None:
        b, d, T = 0.02, 2.0, self.T   # slow on purpose: a stalled host cannot throw it
        th, ps, dth, dps = self.x
        dth += T * (b * vp - d * dth)
        dps += T * (b * vy - d * dps)
        self.x = [th + T * dth, ps + T * dps, dth, dps]
        self.steps += 1


class MinimalRig:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((args.listen.rpartition(":")[0], int(args.listen.rpartition(":")[2])))
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.period = 1.0 / args.rate
        self.scale = [args.full_scale[0], args.full_scale[1]]
        self.limit = [args.limit[0], args.limit[1]]
        self.plant = StandInPlant(self.period)
        self.session = None          # (addr, sysid, compid, nonce)
        self.stop_code = 0
        self.applied = [0.0, 0.0]
        self.answer = None           # (step, datagram) of the last lockstep answer
        self.last_command = None
        self.owner_heartbeat = 0.0
        self.peers: dict = {}
        self.next_heartbeat = 0.0
        self.latched = False

    # --- sending ---------------------------------------------------------------
    def send(self, msgs: list, addr) -> bytes:
        data = b"".join(m.pack(self.mav) for m in msgs)
        self.sock.sendto(data, addr)
        return data

    def sample(self) -> list:
        usec = round(self.plant.steps * self.period * 1e6)
        armed = self.session is not None
        live = armed and not self.latched
        active = ((ACTIVE_ARMED if armed else 0) | (ACTIVE_WATCHDOG if self.latched else 0)
                  | (0b11 if live else 0) | (self.stop_code << STOP_SHIFT))
        aos = self.mav.actuator_output_status_encode(
            usec, active, self.applied + self.applied + [0.0] * 28)
        th, ps, dth, dps = self.plant.x
        yaw = (-ps + math.pi) % (2 * math.pi) - math.pi       # NED yaw = -psi, wrapped
        cp, sp = math.cos(th / 2), math.sin(th / 2)           # ZYX, roll 0: [w, x, y, z]
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        q = [cp * cy, -sp * sy, sp * cy, cp * sy]
        r = -dps                                              # NED yaw rate
        hsq = self.mav.hil_state_quaternion_encode(
            usec, q, -r * math.sin(th), dth, r * math.cos(th), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        return [aos, hsq]

    def heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_HIL_ENABLED
        if self.session is not None:
            base |= ARMED
        custom = (1 if self.args.lockstep else 0) | (4 if self.latched else 0)
        hb = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_HELICOPTER,
                                       mavlink2.MAV_AUTOPILOT_GENERIC, base, custom,
                                       mavlink2.MAV_STATE_STANDBY, 3)
        for addr in list(self.peers):
            self.send([hb], addr)

    def profile(self, addr) -> None:
        a = self.args
        values = [("H2D_PROFILE", 1.0), ("H2D_PERIOD", self.period),
                  ("H2D_FS_P", self.scale[0]), ("H2D_FS_Y", self.scale[1]),
                  ("H2D_VLIM_P", self.limit[0]), ("H2D_VLIM_Y", self.limit[1]),
                  ("H2D_PITCH_MIN", a.pitch_stops[0]), ("H2D_PITCH_MAX", a.pitch_stops[1])]
        self.send([self.mav.param_value_encode(n.encode(), v, mavlink2.MAV_PARAM_TYPE_REAL32,
                                               len(values), i)
                   for i, (n, v) in enumerate(values)], addr)

    # --- receiving -------------------------------------------------------------
    def owner(self, msg, addr) -> bool:
        s = self.session
        return s is not None and s[:3] == (addr, msg.get_srcSystem(), msg.get_srcComponent())

    def end_session(self, code: int) -> None:
        self.session, self.stop_code = None, code
        self.applied = [0.0, 0.0]

    def handle(self, msg, addr, now: float) -> None:
        kind = msg.get_type()
        self.peers[addr] = now
        if kind == "HEARTBEAT" and self.owner(msg, addr):
            self.owner_heartbeat = now
        elif kind == "PARAM_REQUEST_LIST":
            self.profile(addr)
        elif kind == "COMMAND_LONG" and msg.command == ARM_DISARM:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.session is not None and not self.owner(msg, addr):
                self.send([self.mav.command_ack_encode(ARM_DISARM, mavlink2.MAV_RESULT_DENIED,
                                                       DENY_IN_USE, 0, *src),
                           self.mav.statustext_encode(mavlink2.MAV_SEVERITY_WARNING,
                                                      b"rig in use by another host")], addr)
                return
            nonce = int(msg.param2)
            if msg.param1 == 1.0 and self.session is None:
                self.session = (addr, *src, nonce)
                self.stop_code, self.latched, self.last_command = 0, False, None
                self.owner_heartbeat = now
                if self.args.lockstep:   # each session is an episode from rest at step 0
                    self.plant = StandInPlant(self.period)
                    self.answer = None
            elif msg.param1 == 0.0:
                self.end_session(STOP_DISARM)
            result = mavlink2.MAV_RESULT_ACCEPTED
            self.send([self.mav.command_ack_encode(ARM_DISARM, result, 0, nonce, *src)], addr)
            if self.session is not None:
                self.send(self.sample(), addr)   # the first sample of the run
        elif kind == "COMMAND_LONG" and msg.command == REQUEST_MESSAGE:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            free = self.session is None or self.owner(msg, addr)
            if msg.param1 != HIL_STATE_QUATERNION:
                result, progress = mavlink2.MAV_RESULT_UNSUPPORTED, 0
            elif not free:
                result, progress = mavlink2.MAV_RESULT_DENIED, DENY_IN_USE
            else:
                result, progress = mavlink2.MAV_RESULT_ACCEPTED, 0
            self.send([self.mav.command_ack_encode(REQUEST_MESSAGE, result, progress, 0,
                                                   *src)], addr)
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                self.send(self.sample(), addr)   # the state now (lockstep: no step)
        elif kind == "HIL_ACTUATOR_CONTROLS":
            if not self.owner(msg, addr) or msg.controls[NONCE_CONTROL] != self.session[3]:
                return
            k = round(msg.time_usec / (self.period * 1e6))
            if self.args.lockstep and k != self.plant.steps:
                if self.answer is not None and k == self.answer[0]:
                    self.sock.sendto(self.answer[1], addr)   # a resend: answer again
                return
            c = msg.controls
            if not all(math.isfinite(v) for v in c[:2]):
                return
            volts = [max(-1.0, min(1.0, c[i])) * self.scale[i] for i in (0, 1)]
            volts = [max(-self.limit[i], min(self.limit[i], volts[i])) for i in (0, 1)]
            if not msg.mode & ARMED or self.latched:
                volts = [0.0, 0.0]
            self.applied, self.last_command = volts, now
            if self.args.lockstep:
                self.plant.step(*volts)
                self.answer = (k, self.send(self.sample(), addr))

    # --- loop ------------------------------------------------------------------
    def serve(self) -> None:
        deadline = time.monotonic()
        while True:
            now = time.monotonic()
            timeout = 0.005 if self.args.lockstep else max(0.0, deadline - now)
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if ready:
                data, addr = self.sock.recvfrom(65535)
                for msg in self.mav.parse_buffer(data) or []:
                    self.handle(msg, addr, time.monotonic())
            now = time.monotonic()
            if now >= self.next_heartbeat:
                self.next_heartbeat = now + 1.0
                self.heartbeat()
            s = self.session
            if s is not None and now - self.owner_heartbeat > HEARTBEAT_LOSS_S:
                self.end_session(STOP_OWNER_LOST)
            if not self.args.lockstep and now >= deadline:
                deadline += self.period
                if s is not None and self.last_command is not None and \
                        now - self.last_command + self.period > self.args.watchdog_ms * 1e-3:
                    self.latched, self.stop_code = True, STOP_WATCHDOG
                    self.applied = [0.0, 0.0]
                self.plant.step(*(self.applied if s is not None else (0.0, 0.0)))
                if s is not None:
                    self.send(self.sample(), s[0])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", default="127.0.0.1:14570", metavar="HOST:PORT")
    p.add_argument("--lockstep", action="store_true")
    p.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz")
    p.add_argument("--full-scale", type=float, nargs=2, default=(256.0, 256.0),
                   metavar=("SP", "SY"), help="V at controls = 1 (paper preset: 256 256)")
    p.add_argument("--limit", type=float, nargs=2, default=(math.inf, math.inf),
                   metavar=("VP", "VY"), help="voltage limits, V (paper preset: none)")
    p.add_argument("--watchdog-ms", type=float, default=50.0,
                   help="real time: zero and latch the outputs this long after the last command")
    p.add_argument("--pitch-stops", type=float, nargs=2,
                   default=(-math.radians(40.5), math.radians(40.5)), metavar=("MIN", "MAX"))
    args = p.parse_args()
    rig = MinimalRig(args)
    host, port = rig.sock.getsockname()
    print(f"minimal rig on {host}:{port}", flush=True)
    try:
        rig.serve()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
