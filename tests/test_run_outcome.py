"""A run is "completed" (exit 0) only if every command reached the plant as sent: the named
outcomes ``breached``, ``degraded (N samples missed)``, ``watchdog latched for N steps`` and
``sensor fault`` exit 1 (twin.run.metrics.run_outcome, heli2dof simulate)."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import pytest

from twin.cli.main import main as heli2dof
from twin.hal import uri as rig_uri
from twin.hal.base import RigBase, StateSample
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.faults import parse_fault
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.sim import SimRig
from twin.plant.params import load_params


class _FreeRunning(RigBase):
    """``sim:`` dressed as a free-running rig: its sample time jumps ``jump_s`` forward at
    step ``at`` (a rig clock that jumped, or a host that stalled), and from step ``skip_at``
    every sample skips ``skip`` sequence numbers (samples the host never read)."""

    lockstep = False

    def __init__(self, params, *, jump_s: float = 0.0, at: int = 10**9,
                 skip: int = 0, skip_at: int = 10**9, skip_every: int = 1) -> None:
        self.sim = SimRig(params)
        self.params, self.period = self.sim.params, self.sim.period
        self.jump_s, self.at = jump_s, at
        self.skip, self.skip_at, self.skip_every = skip, skip_at, skip_every
        self.k = 0
        self.extra_seq = 0

    def open(self) -> None: self.sim.open()
    def arm(self) -> None: self.sim.arm()
    def disarm(self) -> None: self.sim.disarm()
    def close(self) -> None: self.sim.close()
    def write(self, u) -> None: self.sim.write(u)

    def read(self) -> StateSample:
        s = self.sim.read()
        k = self.k
        self.k += 1
        if k >= self.skip_at and (k - self.skip_at) % self.skip_every == 0:
            self.extra_seq += self.skip
        t = s.t + (self.jump_s if k >= self.at else 0.0)
        return replace(s, seq=s.seq + self.extra_seq, t=t)


@pytest.fixture
def fake_backend(monkeypatch):
    """Register ``fake:`` -> a :class:`_FreeRunning` built with the keywords set here."""
    kw: dict = {}

    def factory(uri, opts, uri_options):
        return _FreeRunning(rig_uri._plant(opts), **kw)

    monkeypatch.setitem(rig_uri.BACKENDS, "fake:", rig_uri.Backend("fake:", factory))
    return kw


def _simulate(tmp_path, *args: str) -> tuple[int, dict]:
    summary = tmp_path / "s.json"
    rc = heli2dof(["simulate", "--no-rrd", "--quiet", "--summary", str(summary), *args])
    return rc, json.loads(summary.read_text())


def test_pid_that_breaches_without_stopping_is_breached_exit_1(tmp_path) -> None:
    # PID on paper ran on through 12 584 breach steps and exited 0 as "completed"
    rc, s = _simulate(tmp_path, "--controller", "pid", "--duration", "3")
    assert s["constraint_breaches"] > 0 and not s["stopped_early"]
    assert rc == 1
    assert s["outcome"] == "breached"


def test_a_law_that_tracks_well_completes_exit_0(tmp_path) -> None:
    rc, s = _simulate(tmp_path, "--controller", "pid", "--params", "quanser-heli",
                      "--duration", "2")
    assert s["outcome"] == "completed", s["outcome"]
    assert s["samples_missed"] == 0 and s["watchdog_latched_steps"] == 0
    assert rc == 0


def test_an_open_loop_profile_is_not_judged_by_breaches(tmp_path) -> None:
    rc, s = _simulate(tmp_path, "--controller", "excitation", "--params", "quanser-heli",
                      "--amplitude", "3", "0", "--offset", "8", "0", "--duration", "2")
    assert s["constraint_breaches"] > 0
    assert s["outcome"] == "completed" and rc == 0


def test_host_watchdog_latched_for_the_rest_of_the_run_is_not_completed(
        tmp_path, fake_backend) -> None:
    # a free-running rig whose clock jumps 5 s forward: the host watchdog latched zero
    # output for the rest of the run, which was then reported "completed", exit 0
    fake_backend.update(jump_s=5.0, at=1806)
    rc, s = _simulate(tmp_path, "--rig", "fake:", "--controller", "lqr", "--params",
                      "quanser-heli", "--duration", "3")
    assert not s["stopped_early"]
    assert rc == 1
    assert s["watchdog_latched_steps"] == 3000 - 1806
    assert f"watchdog latched for {3000 - 1806} steps" in s["outcome"]


def test_missed_samples_beyond_the_budget_are_degraded(tmp_path, fake_backend) -> None:
    fake_backend.update(skip=1, skip_at=100, skip_every=50)   # 1 sample missed every 50
    rc, s = _simulate(tmp_path, "--rig", "fake:", "--controller", "pid", "--params",
                      "quanser-heli", "--duration", "2")
    assert rc == 1
    assert s["max_missed"] == 2   # 0.1 % of 2000 steps
    # the run stops at the first sample beyond the budget rather than run on garbled
    assert s["stopped_early"] and s["stop_reason"].startswith("RealTimeOverrun: the host "
                                                              "missed 3 samples"), s
    assert s["samples_missed"] == 3 and "degraded (3 samples missed)" in s["outcome"]
    rc, s = _simulate(tmp_path, "--rig", "fake:", "--controller", "pid", "--params",
                      "quanser-heli", "--duration", "2", "--max-missed", "38")
    assert s["outcome"] == "completed" and rc == 0


def test_lockstep_and_sim_allow_no_missed_sample() -> None:
    from twin.run.metrics import default_max_missed, run_outcome

    assert default_max_missed(25_000, real_time=False) == 0
    assert default_max_missed(25_000, real_time=True) == 25
    assert run_outcome(stopped_early=False, stop_reason="completed", breached_stop=False,
                       breaches=0, samples_missed=1) == "degraded (1 sample missed)"


def test_outcomes_combine_and_name_every_cause() -> None:
    from twin.run.metrics import run_outcome

    out = run_outcome(stopped_early=True, stop_reason="LinkLost: gone", breached_stop=False,
                      breaches=3, samples_missed=30, max_missed=25, watchdog_steps=7,
                      sensor_fault_steps=2)
    assert out == ("breached; stopped: LinkLost: gone; degraded (30 samples missed); "
                   "watchdog latched for 7 steps; sensor fault (2 steps)")
    assert run_outcome(stopped_early=True, stop_reason="constraint breach: x",
                       breached_stop=True, breaches=1) == "breached"


@pytest.mark.network
def test_rig_reports_a_sensor_fault_in_every_later_sample() -> None:
    # free-running, a host behind real time skipped the one NaN sample and "completed":
    # the rig now says so in every sample after it (ACTUATOR_OUTPUT_STATUS.active bit 29)
    plant = load_params("quanser-heli")
    # the 2 s watchdog: this host is slow on purpose, and a loaded machine slower still
    with serve_in_thread(plant, faults=[parse_fault("nan@0.3")], watchdog_s=2.0) as server:
        host = MavlinkRig(f"udpout:127.0.0.1:{server.address[1]}", plant)
        host.open()
        try:
            host.arm()
            seen = []
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                s = host.read()
                seen.append((s.seq, bool(s.flags.get("rig_sensor_fault")),
                             bool(np.isnan(s.state).any())))
                host.write(np.zeros(2))
                time.sleep(0.01)   # a slow host: reads one sample in about ten
            host.disarm()
        finally:
            host.close()
        assert "nan@0.3" in server.report()["faults"]
    flagged = [i for i, (_, f, _) in enumerate(seen) if f]
    assert flagged, "no sample reported the sensor fault"
    first = flagged[0]
    assert flagged == list(range(first, len(seen))), "the report must last the session"
    assert len(flagged) >= 20
    assert first > 0 and not any(f for _, f, _ in seen[:first])  # none before the fault
