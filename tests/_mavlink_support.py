"""Helpers of the MAVLink tests: raw clients, paper-scenario runs, comparisons."""

from __future__ import annotations

import time

import numpy as np

from controllers import make_controller, make_reference
from twin.hal import open_rig
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.profile import FLAG_EXACT_VOLTS, NONCE_CONTROL, step_to_usec
from twin.hal.mavlink.signing import SigningState
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
NONCE = 4242
FLAG_EXACT = LOCKSTEP | FLAG_EXACT_VOLTS


def client(port: int, sysid: int = 255, key: bytes | None = None,
           link_id: int = 2) -> MavConnection:
    """A raw MAVLink connection to a rig on loopback ``port``."""
    signing = None if key is None else SigningState(key, link_id)
    return MavConnection(f"udpout:127.0.0.1:{port}", system_id=sysid, component_id=190,
                         signing=signing)


def arm_frame(c: MavConnection, value: float = 1.0, nonce: int = NONCE) -> bytes:
    """Pack (and, if keyed, sign) an arm/disarm command without sending it."""
    return c.pack([c.mav.command_long_encode(1, 1, 400, 0, value, nonce, 0, 0, 0, 0, 0)])


def controls_frame(c: MavConnection, volts_norm=(0.0, 0.0), step: int = 0,
                   nonce: int = NONCE, mode: int = ARMED, flags: int = LOCKSTEP,
                   extra=()) -> bytes:
    """Pack one HIL_ACTUATOR_CONTROLS (normalised volts, step number, nonce)."""
    ctl = [0.0] * 16
    ctl[:2] = list(volts_norm)
    ctl[NONCE_CONTROL] = float(nonce)
    for i, v in extra:
        ctl[i] = v
    return c.pack([c.mav.hil_actuator_controls_encode(step_to_usec(step, 1e-3), ctl, mode,
                                                      flags)])


def arm(c: MavConnection, value: float = 1.0, nonce: int = NONCE,
        seen: list | None = None) -> tuple[int, int]:
    """Send an arm/disarm command and return the ACK's (result, progress); the other
    messages received meanwhile go to ``seen``."""
    c.send_raw(arm_frame(c, value, nonce))
    t_end = time.monotonic() + 30.0   # generous: the machines are shared and loaded
    while time.monotonic() < t_end:
        for m, _ in c.poll(0.05):
            if m.get_type() == "COMMAND_ACK" and m.command == 400 \
                    and m.target_system == c.mav.srcSystem:
                return int(m.result), int(m.progress)
            if seen is not None:
                seen.append(m)
    raise AssertionError("no COMMAND_ACK")


def paper_run(uri: str, duration: float = 2.0, controller: str = "annibocc", **kwargs):
    """The paper scenario (ANNIBOCC, seed 0) on ``uri`` for ``duration`` s."""
    plant = load_params(kwargs.pop("params", "paper"))
    ctl = make_controller(controller, plant.model(), plant.control_period,
                          rng=np.random.default_rng(0))
    return run_closed_loop(ctl, open_rig(uri, params=plant, **kwargs),
                           make_reference("paper"), duration)


def diff(x: np.ndarray, y: np.ndarray) -> float:
    """Max |x - y|; unlogged (NaN) entries must coincide and are skipped."""
    assert np.array_equal(np.isnan(x), np.isnan(y))
    return float(np.nanmax(np.abs(x - y))) if np.any(~np.isnan(x)) else 0.0


def max_diff(a, b) -> dict[str, float]:
    """Largest differences of two runs of the same length, per logged signal."""
    n = a.log.n
    assert b.log.n == n, (a.log.n, b.log.n)
    return {
        "state": diff(a.log.state_measured[:n], b.log.state_measured[:n]),
        "true_state": diff(a.log.state_true[:n], b.log.state_true[:n]),
        "tau": diff(a.log.tau[:n - 1], b.log.tau[:n - 1]),
        "u_sent": diff(a.log.u_sent[:n], b.log.u_sent[:n]),
        "t": diff(a.log.t[:n], b.log.t[:n]),
    }
