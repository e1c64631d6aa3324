"""The reference rig of docs/examples/minimal_rig.py (pymavlink only, written from the
profile document) is driven by ``heli2dof simulate --rig``: the profile and its docs cannot
drift apart from the host."""

from __future__ import annotations

import json
from contextlib import AbstractContextManager

import pytest
from _support import ROOT, minimal_rig_process

from twin.cli.main import main as heli2dof

pytestmark = pytest.mark.network

EXAMPLE = ROOT / "docs" / "examples" / "minimal_rig.py"


def minimal_rig(*args: str) -> AbstractContextManager[str]:
    return minimal_rig_process(EXAMPLE, *args)


def test_the_example_imports_nothing_of_heli2dof() -> None:
    text = EXAMPLE.read_text()
    assert "import twin" not in text and "from twin" not in text
    assert "controllers" not in text.replace("# ", "")


# real time on a loaded machine: the host may stall for tens of ms, so the watchdog is
# widened; this test is about the protocol (the 50 ms watchdog is tested on the served twin)
@pytest.mark.parametrize("mode", [("--lockstep",), ("--watchdog-ms", "2000")],
                         ids=["lockstep", "real-time"])
def test_simulate_drives_the_minimal_rig(tmp_path, mode) -> None:
    summary = tmp_path / "s.json"
    with minimal_rig(*mode) as uri:
        rc = heli2dof(["simulate", "--rig", uri, "--controller", "pid", "--duration", "1",
                       "--no-rrd", "--quiet", "--max-missed", "1000000",
                       "--summary", str(summary)])
    s = json.loads(summary.read_text())
    assert s["stop_reason"] == "completed", s["stop_reason"]
    # PID tracks the paper preset's reference badly (breaches: exit 1); the stand-in plant
    # is not the point here, the protocol is: every step ran, and in lockstep nothing was
    # missed or latched (a loaded host misses real-time samples, and its own watchdog may
    # latch: 'degraded', 'watchdog latched')
    lockstep = mode == ("--lockstep",)
    assert not lockstep or (s["watchdog_latched_steps"] == 0 and s["samples_missed"] == 0)
    assert rc == (0 if s["outcome"] == "completed" else 1) and "breached" in s["outcome"]
    assert s["steps"] == 1000 and s["link"]["mode"] == ("lockstep" if lockstep else "real-time")


def test_a_minimal_rig_with_the_wrong_full_scale_is_refused(capsys) -> None:
    with minimal_rig("--lockstep", "--full-scale", "24", "15") as uri:
        rc = heli2dof(["simulate", "--rig", uri, "--duration", "1", "--no-rrd", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "H2D_FS_P = 24 on the rig, 256 here" in err, err


def test_a_second_host_is_refused_by_the_minimal_rig_too(capsys) -> None:
    from twin.hal import RigBusy, open_rig

    with minimal_rig("--lockstep") as uri:
        first = open_rig(uri, params="paper")
        first.open()
        first.arm()
        second = open_rig(uri, params="paper")
        second.open()
        with pytest.raises(RigBusy, match="in use by another host"):
            second.arm()
        second.close()
        first.close()
