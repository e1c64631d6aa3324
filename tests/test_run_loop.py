"""The closed-loop runner (twin.run.loop) on the MuJoCo twin: the paper's claims, safe
stops, and the CLI summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers import make_controller, make_reference
from controllers.base import ControlOutput
from twin.cli.main import main
from twin.hal.sim import SimRig
from twin.plant.params import PRESETS
from twin.run.loop import run_closed_loop, summarize
from twin.run.scenario import PAPER_DURATION_S, scenario_k_a


def run(controller: str, params: str = "paper", duration: float = PAPER_DURATION_S,
        **gains):
    plant = PRESETS[params]
    ctrl = make_controller(controller, plant.model(), plant.control_period, **gains)
    result = run_closed_loop(ctrl, SimRig(plant), make_reference("paper"), duration)
    return result, summarize(result, scenario_k_a(ctrl))


@pytest.fixture(scope="module")
def paper_runs():
    return {name: run(name)[1] for name in ("annibocc", "smc")}


@pytest.mark.slow
def test_annibocc_meets_the_paper_claim(paper_runs):
    s = paper_runs["annibocc"]
    assert not s["stopped_early"] and s["steps"] == 25_000
    assert s["constraint_breaches"] == 0
    assert max(s["max_abs_error_rad"]) <= 0.0087


@pytest.mark.slow
def test_smc_tracks_but_chatters(paper_runs):
    smc, nn = paper_runs["smc"], paper_runs["annibocc"]
    assert max(smc["max_abs_error_rad"]) <= 0.035
    ratio = np.array(smc["input_total_variation"]) / np.array(nn["input_total_variation"])
    assert np.all(ratio >= 5.0), f"TV ratio SMC/ANNIBOCC = {ratio}"


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lqr", "pid"])
def test_lab_baselines_track_on_the_quanser_rig(controller):
    _, s = run(controller, "quanser-heli", duration=10.0)
    assert not s["stopped_early"]
    assert max(s["max_abs_tau"]) <= 24.0
    # the reference swings +-10 deg / +-20 deg; tracking keeps the error well below that
    assert s["max_abs_error_rad"][0] < np.radians(3.0)
    assert s["max_abs_error_rad"][1] < np.radians(5.0)
    assert s["constraint_breaches"] == 0


def test_breach_stops_safely_with_motors_zeroed():
    plant = PRESETS["paper"]
    ctrl = make_controller("annibocc", plant.model(), plant.control_period, k_a=(0.002, 0.002))
    rig = SimRig(plant)
    result = run_closed_loop(ctrl, rig, make_reference("paper"), 5.0)
    assert result.stopped_early and result.stop_reason.startswith("constraint breach")
    assert 0 < result.steps < 5000
    assert not rig.armed
    s = summarize(result, np.array([0.002, 0.002]))
    assert s["constraint_breaches"] >= 1 and s["stopped_early"]
    # the log is intact up to the stop
    assert np.all(np.isfinite(result.log.view("u_d")))


class _Exploding:
    """A controller that fails mid-run (stand-in for any controller bug)."""

    name, dt = "exploding", 1e-3

    def __init__(self, fail_at: int, exc: BaseException) -> None:
        self.k, self.fail_at, self.exc = 0, fail_at, exc

    def reset(self) -> None:
        self.k = 0

    def compute(self, t, measured_state, reference):
        self.k += 1
        if self.k > self.fail_at:
            raise self.exc
        return ControlOutput(np.array([70.0, 0.0]), {"k": float(self.k)})

    def describe(self):
        return {}


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), ValueError("bad")])
def test_interrupt_and_errors_stop_safely(exc):
    rig = SimRig("paper")
    result = run_closed_loop(_Exploding(100, exc), rig, make_reference("paper"), 1.0)
    assert result.stopped_early and result.steps == 100
    assert ("interrupted" if isinstance(exc, KeyboardInterrupt) else "bad") in result.stop_reason
    assert not rig.armed and not rig.is_open


def test_unexpected_error_propagates_after_safe_stop():
    rig = SimRig("paper")
    with pytest.raises(ZeroDivisionError):
        run_closed_loop(_Exploding(10, ZeroDivisionError()), rig, make_reference("paper"), 1.0)
    assert not rig.armed


def test_simulate_cli_writes_summary(tmp_path, capsys):
    path = tmp_path / "s.json"
    code = main(["simulate", "--no-rrd", "--quiet", "--duration", "0.5", "--summary", str(path)])
    assert code == 0
    s = json.loads(path.read_text())
    for key in ("controller", "params", "nominal", "duration_s", "steps", "k_a", "rms_error_rad",
                "max_abs_error_rad", "max_error_over_ka", "constraint_breaches",
                "stopped_early", "stop_reason", "input_total_variation", "max_abs_u_d",
                "max_abs_tau", "wall_s"):
        assert key in s, key
    assert s["controller"] == "annibocc" and s["steps"] == 500 and s["stopped_early"] is False
    assert len(s["k_a"]) == 2 and isinstance(s["constraint_breaches"], int)
    assert "max |error|" in capsys.readouterr().out
