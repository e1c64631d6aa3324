"""The lockstep step's work, budgeted where the load cannot move it: the Python function
calls and the C calls of one step on each side (issue 23 item 6).

A lockstep step's wall time is mostly the CPU of both sides (docs/mavlink.md, Lockstep
speed); a call is the unit of that CPU that a change adds or removes. The served twin and
the host run in one thread over real loopback sockets: the rig's turn (poll, the command,
the twin's step, the answer) runs inside the host's send, as ``tools/mavlink_check.py
parts`` does, the host's wait spinning (``LOCKSTEP_SPIN_POLICY = "always"``: the count
does not depend on the load). ``sys.setprofile`` counts each side's ``call`` and
``c_call`` events; the median step over 120 steps after 100 (the 1 Hz HEARTBEAT and the
peer expiry fall on a few steps only). The budgets are this tree's counts: a change that
adds a call to the per-step path fails here and must say why in docs/mavlink.md.
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np
import pytest
from _support import load_tool

from twin.hal.mavlink import RigServer
from twin.hal.mavlink import profile as mav_profile
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import MavConnection
from twin.plant.params import load_params

#: per step: (Python calls, C calls) of each side, the one-frame sample (the served twin's
#: default for a lockstep host) and the three-message sample (``slim=False``)
BUDGET = {
    "slim": {"host": (27, 52), "rig": (31, 53)},
    "full": {"host": (39, 69), "rig": (35, 83)},
}
#: the same steps on 2026-12-21's main (3a0644e), for the record: host (36, 68), rig
#: (42, 57) with the one-frame sample; host (48, 85), rig (45, 87) with the three


def _step_counts(monkeypatch: pytest.MonkeyPatch, slim: bool, steps: int = 120,
                 skip: int = 100) -> dict[str, tuple[float, float]]:
    """The median (Python, C) calls of one lockstep step (write, then read) per side."""
    # the host's wait spins whatever the machine's load (the adaptive policy pauses the
    # spin while the CPU is contended, and its wait then takes another path)
    monkeypatch.setattr(mav_profile, "LOCKSTEP_SPIN_POLICY", "always")
    p = load_params("paper")
    srv = RigServer("udpin:127.0.0.1:0", "paper", lockstep=True)
    host = MavlinkRig(f"udpout:127.0.0.1:{srv.address[1]}", p, slim=slim)
    side = ["host"]
    counts: Counter = Counter()
    # monkeypatch restores send_raw whatever happens; the tool's harness replaces it
    monkeypatch.setattr(MavConnection, "send_raw", MavConnection.send_raw)
    load_tool("mavlink_check").serve_inside_send(srv, MavConnection, side)

    def profile(frame, event, arg):
        if event == "call":
            counts[side[0], 0] += 1
        elif event == "c_call":
            counts[side[0], 1] += 1

    per: dict[str, list[tuple[int, int]]] = {"host": [], "rig": []}
    try:
        host.open()
        host.arm()
        host.read()
        u = np.array([0.5, -0.3])
        for k in range(skip + steps):
            counts.clear()
            if k >= skip:
                sys.setprofile(profile)
            host.write(u)
            host.read()
            sys.setprofile(None)
            if k >= skip:
                for s in per:
                    per[s].append((counts[s, 0], counts[s, 1]))
    finally:
        sys.setprofile(None)
        host.close()
        srv.close()
    return {s: (float(np.median([c[0] for c in v])), float(np.median([c[1] for c in v])))
            for s, v in per.items()}


@pytest.mark.parametrize("form", ["slim", "full"])
def test_lockstep_step_stays_within_its_call_budget(monkeypatch: pytest.MonkeyPatch,
                                                    form: str) -> None:
    got = _step_counts(monkeypatch, slim=form == "slim")
    for side, (py, c) in BUDGET[form].items():
        assert got[side][0] <= py and got[side][1] <= c, (
            f"{form} sample, {side}: {got[side][0]:g} Python and {got[side][1]:g} C calls "
            f"a lockstep step, budget {py} and {c} (docs/mavlink.md, Lockstep speed)")
