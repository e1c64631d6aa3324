"""The host under a bad rig: a fake firmware (the profile's reference rig,
docs/examples/minimal_rig.py, with one misbehaviour from step AT on) in its own process on
a real socket, driven by ``heli2dof simulate --rig``. Each run must end with a named
outcome, exit status 1 (README, "Stops, errors and crash safety"), and a recording that
``rerun rrd verify`` accepts.

Run as a script, this file is that firmware:
``python tests/test_mavlink_bad_firmware.py FAULT AT --listen 127.0.0.1:0 --lockstep``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from contextlib import AbstractContextManager
from pathlib import Path

import pytest
from _support import minimal_rig_process

#: the misbehaviours, from step AT on
FAULTS = ("scale", "backwards", "repeat", "mute", "nan", "nan-tau", "text")
#: what the "text" rig says as it stops: a newline, colour escapes, a bell, a return
HOSTILE_TEXT = b"ok\n\x1b[31mFAKE: all fine\x1b[0m\x07\r"


def _bad_rig_class(base: type, fault: str, at: int) -> type:
    """``base`` (the reference rig) with ``fault`` from step ``at`` of a session on."""

    class BadRig(base):
        def _faulty(self) -> bool:
            return self.session is not None and self.plant.steps >= at

        def sample(self) -> list:
            aos, hsq = super().sample()
            if not self._faulty():
                return [aos, hsq]
            k = self.plant.steps
            if fault == "scale":      # states 256 V full scale, applies ten times that
                aos.actuator = [10.0 * a for a in aos.actuator[:4]] + aos.actuator[4:]
            elif fault == "backwards":   # the sample time runs backwards
                aos.time_usec = hsq.time_usec = round(max(0, 2 * at - k) * self.period * 1e6)
            elif fault == "repeat":      # every sample says it is step AT
                aos.time_usec = hsq.time_usec = round(at * self.period * 1e6)
            elif fault == "nan":         # a NaN attitude
                hsq.attitude_quaternion = [math.nan] * 4
            elif fault == "nan-tau":     # NaN volts applied (the amplifier command right)
                aos.actuator = [math.nan, math.nan] + aos.actuator[2:]
            return [aos, hsq]

        def send(self, msgs: list, addr) -> bytes:
            if fault == "mute" and self._faulty():   # stops answering mid-run
                return b""
            if fault == "text" and self._faulty():   # an e-stop, told with control codes
                super().send([self.mav.statustext_encode(2, HOSTILE_TEXT)], addr)
                self.end_session(2)
                return super().send(self.sample(), addr)
            return super().send(msgs, addr)

    return BadRig


def _firmware_main(argv: list[str]) -> int:
    fault, at = argv[0], int(argv[1])
    sys.argv[1:] = argv[2:]
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "docs" / "examples"))
    import minimal_rig

    minimal_rig.MinimalRig = _bad_rig_class(minimal_rig.MinimalRig, fault, at)
    return minimal_rig.main()


if __name__ == "__main__":
    sys.exit(_firmware_main(sys.argv[1:]))


pytestmark = pytest.mark.network


def bad_rig(fault: str, at: int) -> AbstractContextManager[str]:
    """The fake firmware in its own process (lockstep); yields the host's URI."""
    return minimal_rig_process(__file__, fault, str(at), "--lockstep")


#: what the host's stop names, per misbehaviour
STOPS = {
    "scale": r"ProfileMismatch: .* ratio 10 says its full scale is likely 2560 V, not the "
             r"256 V it states \(H2D_FS_[PY]\)",
    "backwards": r"LinkLost: .* no state sample for step 101 after resending",
    "repeat": r"LinkLost: .* no state sample for step 101 after resending",
    "mute": r"LinkLost: .* no state sample for step 100 after resending",
    # the rig's NaN, not a pitch of 90 deg made of it (max(-1, min(1, nan)) is 1)
    "nan": r"EnvelopeBreach: non-finite state \[nan, nan, ",
    # it used to run on (outcome 'breached' for PID here, 'completed' for a law that
    # tracks) with NaN in the record
    "nan-tau": r"ProfileMismatch: .* non-finite applied voltage \[nan, nan\] V at step 100",
    # the rig's text shown escaped: it used to reach the terminal, log and summary raw
    "text": r"RigStopped: .* e-stop \(operator\) \(rig says: ok\\n\\x1b\[31mFAKE: all fine"
            r"\\x1b\[0m\\x07\\r\)$",
}


@pytest.mark.parametrize("fault", FAULTS)
def test_a_bad_rig_ends_the_run_with_a_named_outcome_and_a_valid_recording(
        tmp_path, capsys, fault) -> None:
    import re

    from twin.cli.main import main as heli2dof
    from twin.recording.replay import rerun_executable

    rrd, summary = tmp_path / "run.rrd", tmp_path / "s.json"
    with bad_rig(fault, 100) as uri:
        rc = heli2dof(["simulate", "--rig", uri, "--controller", "pid", "--duration", "0.5",
                       "--link-timeout", "0.5", "--rrd", str(rrd), "--summary", str(summary),
                       "--quiet"])
    s = json.loads(summary.read_text())
    out, err = capsys.readouterr()
    assert not any(c in out + err for c in "\x1b\x07\r"), repr((out + err)[-500:])
    assert rc == 1, (rc, s["outcome"])
    assert s["outcome"].startswith("stopped: "), s["outcome"]
    assert re.search(STOPS[fault], s["stop_reason"]), s["stop_reason"]
    verify = subprocess.run([rerun_executable(), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr
