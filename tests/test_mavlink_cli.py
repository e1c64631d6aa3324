"""The two-terminal path with the real commands: ``heli2dof rig --listen ...`` in its own
process, a controller on the host; free-running at 500 Hz with jitter figures, and
``heli2dof simulate --rig udpout:...`` against ``--lockstep``."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time

import numpy as np
import pytest

from controllers import make_controller, make_reference
from twin.cli.main import main as heli2dof
from twin.hal import open_rig
from twin.hal.loopback import free_udp_port
from twin.plant.params import load_params
from twin.run.loop import run_closed_loop

pytestmark = pytest.mark.network
log = logging.getLogger(__name__)


def _rig_process(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "twin.cli.main", "rig", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 20.0) -> str:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    assert proc.returncode == 0, err
    return out


def test_free_running_500hz_reports_jitter_and_overruns(tmp_path, record_property) -> None:
    plant = load_params("paper").replace(control_rate_hz=500.0, name="paper-500hz")
    params = tmp_path / "paper500.toml"
    plant.save(params)
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    proc = _rig_process("--listen", f"udpin:127.0.0.1:{port}", "--params", str(params),
                        "--duration", "6", "--stats", str(stats))
    try:
        ctl = make_controller("pid", plant.model(), plant.control_period)
        rig = open_rig(f"udpout:127.0.0.1:{port}", params=str(params))
        rig.rig.connect_timeout = 10.0  # the rig process imports MuJoCo first
        result = run_closed_loop(ctl, rig, make_reference("paper"), 3.0)
    finally:
        _finish(proc)
    assert not result.stopped_early, result.stop_reason
    report = json.loads(stats.read_text())
    timing = report["timing"]
    record_property("free_running_500hz_timing", json.dumps(timing))
    log.warning("free-running 500 Hz: jitter p50 %.1f us, p99 %.1f us, max %.1f us, "
                "%d overruns in %d cycles", 1e6 * timing["jitter_p50_s"],
                1e6 * timing["jitter_p99_s"], 1e6 * timing["jitter_max_s"],
                timing["overruns"], timing["cycles"])
    # the contract is that timing is measured and reported; its size depends on the
    # machine's load (tools/mavlink_check.py measures it), so no speed bound is asserted:
    # the figures must agree with each other
    assert timing["period_s"] == pytest.approx(2e-3)
    assert timing["cycles"] == report["steps"]          # one twin step per timed cycle
    # the cycles span the --duration (6 s), however long each one took
    assert (timing["cycles"] - 1) * timing["mean_period_s"] == pytest.approx(6.0, abs=0.5)
    # the largest period error bounds the error of the mean period
    assert timing["jitter_max_s"] >= abs(timing["mean_period_s"] - timing["period_s"])
    assert timing["jitter_p50_s"] > 0.0 and isinstance(timing["overruns"], int)
    # the host saw the rig's clock: every sample is a new one, a whole number of rig periods
    # after the last (more than one where the loaded host fell behind the real-time rig)
    ticks = np.diff(result.log.t[:result.log.n]) / plant.control_period
    assert result.log.n == 1500 and np.all(ticks >= 1.0 - 1e-6)
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-3)


def test_simulate_cli_against_rig_cli_in_lockstep(tmp_path) -> None:
    port = free_udp_port()
    proc = _rig_process("--listen", f"udpin:127.0.0.1:{port}", "--lockstep",
                        "--duration", "30")
    try:
        time.sleep(0.1)
        summary = tmp_path / "summary.json"
        rc = heli2dof(["simulate", "--rig", f"udpout:127.0.0.1:{port}", "--duration", "1",
                       "--no-rrd", "--quiet", "--summary", str(summary)])
        sim = tmp_path / "sim.json"
        assert heli2dof(["simulate", "--duration", "1", "--no-rrd", "--quiet",
                         "--summary", str(sim)]) == 0
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
    assert rc == 0
    a, b = json.loads(summary.read_text()), json.loads(sim.read_text())
    assert a["steps"] == 1000 and not a["stopped_early"]
    for key in ("rms_error_rad", "max_abs_error_rad", "max_abs_tau", "input_total_variation"):
        assert np.array_equal(a[key], b[key]), key
