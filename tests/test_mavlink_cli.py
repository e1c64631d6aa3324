"""The two-terminal path with the real commands: ``heli2dof rig --listen ...`` in its own
process (port 0), a controller on the host; free-running at 500 Hz with jitter figures,
``heli2dof simulate --rig`` against ``--lockstep``, and the errors a careless user sees."""

from __future__ import annotations

import json
import logging
import signal
import subprocess
import sys

import numpy as np
import pytest

from controllers import make_controller, make_reference
from twin.cli.main import main as heli2dof
from twin.hal import RigStopped, open_rig
from twin.hal.loopback import HELI2DOF, serve_in_process
from twin.hal.mavlink.server import RigServer
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network
log = logging.getLogger(__name__)


def test_free_running_500hz_reports_jitter_and_overruns(tmp_path, record_property) -> None:
    plant = load_params("paper").replace(control_rate_hz=500.0, name="paper-500hz")
    params = tmp_path / "paper500.toml"
    plant.save(params)
    stats = tmp_path / "stats.json"
    # a loaded machine can stall the host for tens of ms: this test is about the timing
    # report, so the rig watchdog is widened (its 50 ms are tested in test_mavlink_robustness)
    # (no --duration: the rig serves until SIGTERM, so it cannot be signalled mid-exit)
    with serve_in_process("--params", str(params), "--watchdog-ms", "1000",
                          "--stats", str(stats)) as rig_proc:
        ctl = make_controller("pid", plant.model(), plant.control_period)
        rig = open_rig(rig_proc.uri, params=str(params))
        result = run_closed_loop(ctl, rig, make_reference("paper"), 2.0)
        rc, _, _ = rig_proc.finish()
    assert rc == 128 + signal.SIGTERM
    assert not result.stopped_early, result.stop_reason
    report = json.loads(stats.read_text())
    timing = report["timing"]
    record_property("free_running_500hz_timing", json.dumps(timing))
    log.warning("free-running 500 Hz: jitter p50 %.1f us, p99 %.1f us, max %.1f us, "
                "%d overruns in %d cycles", 1e6 * timing["jitter_p50_s"],
                1e6 * timing["jitter_p99_s"], 1e6 * timing["jitter_max_s"],
                timing["overruns"], timing["cycles"])
    # the contract is that timing is measured and reported; its size depends on the
    # machine's load, so no speed bound is asserted (tools/mavlink_check.py measures it)
    assert timing["period_s"] == pytest.approx(2e-3)
    assert timing["cycles"] == report["steps"]          # one twin step per timed cycle
    # the largest period error bounds the error of the mean period
    assert timing["jitter_max_s"] >= abs(timing["mean_period_s"] - timing["period_s"])
    assert timing["jitter_p50_s"] > 0.0      # a real clock never hits the period exactly
    # the host took 1000 fresh samples (below), so the rig ran at least as many cycles
    assert timing["cycles"] >= 1000 and isinstance(timing["overruns"], int)
    # the host saw the rig's clock: every sample is a new one, a whole number of rig periods
    # after the last (more than one where the loaded host fell behind the real-time rig)
    ticks = np.diff(result.log.t[:result.log.n]) / plant.control_period
    assert result.log.n == 1000 and np.all(ticks >= 1.0 - 1e-6)
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-3)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_rig_stops_cleanly_on_a_stop_signal_mid_run(tmp_path, sig: signal.Signals) -> None:
    """A supervisor's SIGTERM (or a closed terminal's SIGHUP) while a host is armed: the
    rig zeroes its outputs, writes its stats and exits 128 + signum, as simulate does; the
    host is told it disarmed."""
    stats = tmp_path / "stats.json"
    with serve_in_process("--lockstep", "--stats", str(stats)) as rig_proc:
        rig = open_rig(rig_proc.uri, params="paper")
        rig.open()
        rig.arm()
        for _ in range(50):
            rig.read()
            rig.write(np.array([1.0, 2.0]))
        rig.read()  # the answer to the 50th command: the rig has stepped 50 times
        rig_proc.proc.send_signal(sig)
        # let it exit on that signal alone: finish() sends SIGTERM to a rig still running,
        # and one arriving while the interpreter finalises (its handlers restored to the
        # default) killed it with -15 under load
        rig_proc.proc.wait(timeout=60)
        rc, out, err = rig_proc.finish()
        with pytest.raises(RigStopped) as stopped:  # the rig's last word, not a timeout
            for _ in range(10):
                rig.read()
                rig.write(np.array([1.0, 2.0]))
        rig.close()
    assert stopped.value.cause == "shutdown" and "the rig was shut down" in str(stopped.value)
    assert rc == 128 + sig, err
    assert f"stopped ({sig.name})" in err and "Traceback" not in err
    report = json.loads(stats.read_text())
    assert report == json.loads(out) and report["steps"] == 50


def test_simulate_cli_against_rig_cli_in_lockstep(tmp_path) -> None:
    summary, sim = tmp_path / "summary.json", tmp_path / "sim.json"
    with serve_in_process("--lockstep") as rig_proc:
        rc = heli2dof(["simulate", "--rig", rig_proc.uri, "--duration", "1", "--rrd",
                       str(tmp_path / "run.rrd"), "--quiet", "--summary", str(summary)])
    assert rc == 0, (summary.read_text() if summary.exists() else None, rig_proc.stderr_tail)
    # the link quality is in the recording too, read back by rerun's own tool
    printed = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print",
                              str(tmp_path / "run.rrd")], capture_output=True, text=True,
                             timeout=60)
    assert "/meta/link" in printed.stdout, printed.stderr
    assert heli2dof(["simulate", "--duration", "1", "--no-rrd", "--quiet",
                     "--summary", str(sim)]) == 0
    a, b = json.loads(summary.read_text()), json.loads(sim.read_text())
    assert a["steps"] == 1000 and not a["stopped_early"]
    for key in ("rms_error_rad", "max_abs_error_rad", "max_abs_tau", "input_total_variation"):
        assert np.array_equal(a[key], b[key]), key
    link = a["link"]
    assert link["mode"] == "lockstep" and link["rtt_samples"] == 1000
    assert 0 < link["rtt_p50_ms"] <= link["rtt_p99_ms"] <= link["rtt_max_ms"]


def _cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", HELI2DOF, *args],
                          capture_output=True, text=True, timeout=timeout)


def test_no_rig_listening_is_a_clean_error_naming_the_uri() -> None:
    out = _cli("simulate", "--rig", "udpout:127.0.0.1:9", "--no-rrd", "--duration", "1")
    assert out.returncode == 2, out.stderr
    assert out.stderr.startswith("heli2dof simulate: error: ")
    assert "udpout:127.0.0.1:9" in out.stderr and "Traceback" not in out.stderr


def test_non_loopback_binds_need_allow_remote(capsys) -> None:
    for listen in ("udpin:0.0.0.0:0", "tcp:0.0.0.0:0"):
        assert heli2dof(["rig", "--listen", listen, "--duration", "0.1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("heli2dof rig: error: ") and "--allow-remote" in err, err
    assert heli2dof(["simulate", "--rig", "udpin:0.0.0.0:0", "--no-rrd", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("heli2dof simulate: error: ") and "--allow-remote" in err, err
    server = RigServer("udpin:0.0.0.0:0", "paper", allow_remote=True)
    assert server.address[0] == "0.0.0.0"
    server.close()


def test_bad_inject_spec_is_a_clean_error(capsys) -> None:
    assert heli2dof(["rig", "--inject", "estpo@3", "--duration", "0.1"]) == 2
    assert "unknown fault 'estpo@3'" in capsys.readouterr().err
