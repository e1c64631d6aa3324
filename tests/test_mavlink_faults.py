"""Fault injection on the served twin (``heli2dof rig --inject``) and what the host does
with each fault."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _mavlink_support import max_diff, paper_run

from twin.cli.main import main as heli2dof
from twin.hal import EnvelopeBreach, RigStopped, StaleState
from twin.hal.loopback import serve_in_process, serve_in_thread
from twin.hal.mavlink.faults import Fault, parse_fault

pytestmark = pytest.mark.network


def test_fault_specs_parse_and_bad_ones_are_named() -> None:
    assert parse_fault("estop@3") == Fault("estop", 3.0)
    assert parse_fault("drop:0.05") == Fault("drop", 0.0, 0.05)
    assert parse_fault("delay:20@1.5") == Fault("delay", 1.5, 0.02)
    assert parse_fault("freeze").spec() == "freeze@0"
    for bad, why in (("estpo", "unknown fault"), ("drop", "needs an argument"),
                     ("nan:3", "takes no argument"), ("drop:2", r"\[0, 1\]"),
                     ("estop@x", "not a number"), ("delay:-1", "delay must")):
        with pytest.raises(ValueError, match=why):
            parse_fault(bad)


def _run_with(spec: str, duration: float = 1.0, **kwargs):
    with serve_in_thread("paper", lockstep=True, faults=[parse_fault(spec)]) as server:
        run = paper_run(f"udpout:127.0.0.1:{server.address[1]}", duration, **kwargs)
        return run, server.report()


@pytest.mark.parametrize("fault,error,says,stop_s", [
    ("estop@0.5", "RigStopped", "e-stop", 0.5),
    ("freeze@0.5", "StaleState", "the sample time stayed at 0.5000 s", 0.6)])
def test_cli_host_stops_on_a_fault_with_its_reason(tmp_path, fault, error, says,
                                                   stop_s) -> None:
    """``simulate --rig`` against ``rig --inject``: exit 1, the reason names the fault, at
    the fault's time in sim time (a freeze is noticed 0.1 s later), the recording kept."""
    summary = tmp_path / "s.json"
    rrd = tmp_path / "run.rrd"
    with serve_in_process("--lockstep", "--inject", fault) as rig_proc:
        rc = heli2dof(["simulate", "--rig", rig_proc.uri, "--duration", "2", "--quiet",
                       "--rrd", str(rrd), "--summary", str(summary)])
    s = json.loads(summary.read_text())
    assert rc == 1
    assert s["stopped_early"] and says in s["stop_reason"], s["stop_reason"]
    assert s["stop_reason"].startswith(error)
    assert abs(s["steps"] * 1e-3 - stop_s) <= 0.002, s["steps"]
    assert rrd.exists() and rrd.stat().st_size > 0  # the recording is kept


def test_drop_loses_datagrams_and_lockstep_still_equals_sim() -> None:
    sim = paper_run("sim:", 1.0)
    run, report = _run_with("drop:0.05")
    assert not run.stopped_early, run.stop_reason
    assert report["answered_from_cache"] > 0 and report["steps"] == 1000
    assert max_diff(sim, run)["true_state"] == 0.0


@pytest.mark.parametrize("exact", [True, False], ids=["exact", "float32-only"])
def test_freeze_keeps_samples_coming_and_the_host_stops_on_the_stale_state(exact) -> None:
    """A stuck estimator: samples keep arriving, with the state (and its time) of T. With
    the supplement the host sees the sample time stand still (0.1 s); from a rig without
    it, the state bit for bit the same while the commands move (0.25 s)."""
    with serve_in_thread("paper", lockstep=True, exact=exact,
                         faults=[parse_fault("freeze@0.3")]) as server:
        run = paper_run(f"udpout:127.0.0.1:{server.address[1]}", 3.0)
        report = server.report()
    assert run.stopped_early and isinstance(run.error, StaleState), run.stop_reason
    assert "state stopped updating" in run.stop_reason
    frozen_for = run.steps - 300
    log = run.log
    assert report["faults"] == ["freeze@0.3"]
    if exact:
        assert "sample time stayed at 0.3000 s" in run.stop_reason
        assert 95 <= frozen_for <= 105, run.steps
    else:
        assert "bit for bit the same" in run.stop_reason
        assert 245 <= frozen_for <= 300, run.steps
    # the host logged the stale samples it was given (the recording keeps them) ...
    stale = log.state_measured[300:run.steps]
    assert np.all(stale == stale[0])
    # ... while the rig stepped on (its true state, sent with the supplement, moved; the
    # loop's clock is the frozen sample time there, so its commands stood still)
    assert report["steps"] >= run.steps
    if exact:
        assert not np.all(log.state_true[300:run.steps] == log.state_true[300])
    else:  # the commands moved: the sign that the state should have
        assert not np.all(log.u_sent[300:run.steps] == log.u_sent[300])
    assert report["stops"][-1]["cause"] == "disarm"  # the host disarmed it


@pytest.mark.parametrize("spec,match", [("nan@0.2", "non-finite state"),
                                        ("glitch@0.2", "pitch")])
def test_a_bad_sample_trips_the_host_envelope(spec: str, match: str) -> None:
    run, _ = _run_with(spec)
    assert run.stopped_early and isinstance(run.error, EnvelopeBreach), run.stop_reason
    assert match in run.stop_reason
    assert abs(run.steps - 200) <= 1


def test_delay_in_real_time_past_max_latency_stops_the_host(tmp_path) -> None:
    summary = tmp_path / "s.json"
    with serve_in_process("--inject", "delay:30@0.2", "--watchdog-ms", "1000") as rig_proc:
        rc = heli2dof(["simulate", "--rig", rig_proc.uri, "--controller", "pid",
                       "--duration", "5", "--no-rrd", "--quiet", "--max-latency-ms", "20",
                       "--max-missed", "1000000", "--summary", str(summary)])
    s = json.loads(summary.read_text())
    assert rc == 1 and s["stop_reason"].startswith("LatencyExceeded"), s["stop_reason"]
    assert "--max-latency-ms 20" in s["stop_reason"]
    assert s["link"]["rtt_max_ms"] > 20.0
    assert s["duration_s"] < 4.0


def test_estop_in_real_time_is_a_rig_stopped_with_the_cause() -> None:
    with serve_in_thread("paper", lockstep=False, watchdog_s=1.0,
                         faults=[parse_fault("estop@0.3")]) as server:
        run = paper_run(f"udpout:127.0.0.1:{server.address[1]}", 3.0, controller="pid")
    assert run.stopped_early and isinstance(run.error, RigStopped), run.stop_reason
    assert run.error.cause == "estop"
