"""What the rig applied, checked: the host compares the amplifier command the rig reports
(ACTUATOR_OUTPUT_STATUS.actuator[2..3]) with what it commanded, and stops a run whose rig
applies another full scale than it states, naming the likely one."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from twin.cli.main import main as heli2dof
from twin.hal.base import ProfileMismatch
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.profile import APPLIED_MISMATCH_STEPS
from twin.plant.params import load_params
from twin.text import counted

pytestmark = pytest.mark.network


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "real-time"])
def test_a_rig_applying_ten_times_its_stated_full_scale_is_stopped(tmp_path, lockstep) -> None:
    # a firmware stating 256 V and applying 2560 V completed with exit 0, reporting 393 V
    # applied for 39 V commanded
    summary = tmp_path / "s.json"
    with serve_in_thread("paper", lockstep=lockstep, watchdog_s=2.0) as server:
        server._scale = (2560.0, 2560.0)   # what it applies; it states 256 V (its profile)
        rc = heli2dof(["simulate", "--rig", f"udpout:127.0.0.1:{server.address[1]}",
                       "--controller", "pid", "--duration", "2", "--no-rrd", "--quiet",
                       "--max-missed", "100000", "--summary", str(summary)])
    s = json.loads(summary.read_text())
    assert rc == 1
    assert s["stopped_early"] and s["stop_reason"].startswith("ProfileMismatch"), s["stop_reason"]
    m = re.search(r"full scale is likely ([\d.]+) V, not the 256 V it states \(H2D_FS_",
                  s["stop_reason"])
    assert m, s["stop_reason"]
    # exact in lockstep; in real time the fit over the link's lag is rough (2569, 2743 seen)
    assert abs(float(m.group(1)) / 2560.0 - 1.0) < (1e-6 if lockstep else 0.25), m.group(1)
    assert s["steps"] < 200


def test_the_check_names_the_channel_and_waits_for_a_run_of_mismatches() -> None:
    plant = load_params("quanser-heli")
    with serve_in_thread(plant, lockstep=True) as server:
        server._scale = (24.0, 30.0)   # yaw applies twice what it states
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        host.open()
        try:
            host.arm()
            k = 0
            with pytest.raises(ProfileMismatch, match=r"on yaw for 5\.000 V commanded") as exc:
                for _ in range(10 * APPLIED_MISMATCH_STEPS):   # bounded: fail, never hang
                    host.read()
                    host.write(np.array([3.0, 5.0]))
                    k += 1
        finally:
            host.close()
    assert k == APPLIED_MISMATCH_STEPS   # the first sample answers no command yet
    assert "10.000 V applied" in str(exc.value) and "likely 30 V" in str(exc.value)
    assert f"commanded, {counted(APPLIED_MISMATCH_STEPS, 'sample')} in a row" in str(exc.value)


def test_a_true_rig_with_link_latency_passes_the_check() -> None:
    """Real time: the rig applies whichever command it got last, a few periods behind the
    host's newest; square waves of +-20 V do not trip the check."""
    plant = load_params("quanser-heli")
    with serve_in_thread(plant, lockstep=False, watchdog_s=2.0) as server:
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        host.open()
        try:
            host.arm()
            t0 = time.monotonic()
            n = 0
            while time.monotonic() - t0 < 0.6:
                host.read()
                v = 20.0 if int((time.monotonic() - t0) / 0.05) % 2 else -20.0
                host.write(np.array([v, -v / 2]))
                n += 1
            host.disarm()
        finally:
            host.close()
    assert n > 50
