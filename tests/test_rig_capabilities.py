"""The Rig protocol declares what the loop, the CLI and the envs need to know about a rig
(issue 22 item 4): lockstep, last_sent, link_quality(), fresh_samples. Every backend
declares them (RigBase's defaults or its own), so no caller probes for an attribute."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import make_controller, make_reference
from twin.hal import SafeRig, open_rig
from twin.hal.base import Rig, RigBase
from twin.hal.mavlink import MavlinkRig
from twin.hal.quanser import QuanserRig
from twin.hal.sim import SimRig
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop
from twin.run.pacing import WallClockPacer


def test_every_backend_is_a_rig_with_its_declared_capabilities() -> None:
    heli = load_params("quanser-heli")
    sim = SimRig(heli)
    mav = MavlinkRig("udpout:127.0.0.1:9", heli)        # not opened: no socket
    for rig in (sim, SafeRig(sim), mav, WallClockPacer(open_rig("sim:"))):
        assert isinstance(rig, Rig)
    assert issubclass(QuanserRig, RigBase) and QuanserRig.lockstep is False
    assert sim.lockstep and SafeRig(sim).lockstep and open_rig("sim:").lockstep
    assert sim.fresh_samples and not RigBase.fresh_samples
    assert sim.link_quality() is None and open_rig("sim:").link_quality() is None
    assert isinstance(mav.link_quality(), dict)
    safe = SafeRig(mav)
    mav.lockstep = True            # learnt from the rig at open: SafeRig follows it
    assert safe.lockstep is True
    np.testing.assert_array_equal(RigBase().last_sent, [0.0, 0.0])
    with pytest.raises(ValueError):
        RigBase().last_sent[0] = 1.0   # the shared default is read-only


def test_the_loop_logs_what_the_rig_declares_it_sent() -> None:
    """u_sent is the rig's last_sent: after the safety layer's clamp behind SafeRig, the
    command itself on a bare backend."""
    heli = load_params("quanser-heli")
    ctl = make_controller("pid", heli.model(), heli.control_period)
    res = run_closed_loop(ctl, open_rig("sim:", params=heli, initial_state=np.array(
        [heli.rest_pitch, 0, 0, 0])), make_reference("paper"), 0.05)
    n = res.log.n
    limits = np.asarray(heli.voltage_limits)
    np.testing.assert_array_equal(res.log.u_sent[:n], np.clip(res.log.u_d[:n], -limits, limits))
    assert np.any(np.abs(res.log.u_d[:n]) > limits)     # the clamp acted: not a tautology
    ctl.reset()
    bare = run_closed_loop(ctl, SimRig(heli), make_reference("paper"), 0.05)
    np.testing.assert_array_equal(bare.log.u_sent[:bare.log.n], bare.log.u_d[:bare.log.n])
