"""validate from a log that starts at rest (issue 23 item 1, validate's half).

- a rig that rested on its pitch stop (quanser-heli, -40.5 deg) and took off along the
  loop's transition (``TakeOffPlanner``): its CSV log (the reference it followed, transition
  included) validated on the same plant and law starts the twin where the rig rested, the
  twin rests with it, and every figure is against the followed reference (fit 100 %); its
  .rrd recording reports the transition and the scenario apart;
- the same log with its angles zeroed at the rig's rest pose (as QUARC zeroes its encoders
  at start) leaves the twin level, off its rest: validate says so (``start``,
  twin_rests_with_rig false, a WARNING line) instead of reporting a silent misfit;
- the real AERO log (hanging at rest for 5 s, motors off): the twin rests with the rig.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.references import make_reference
from controllers.registry import controller_entry
from twin.cli.main import main
from twin.hal import open_rig
from twin.plant.params import load_params
from twin.recording.recorder import recorder_for_cli
from twin.run.loop import run_closed_loop
from twin.run.scenario import run_metadata
from twin.run.takeoff import TakeOffPlanner

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "docs" / "examples"
# ../shared beside the clone (CI, the main checkout), or two levels up (a worktree)
AERO_LOG = next((p for p in (ROOT.parent / "shared", ROOT.parent.parent / "shared")
                 if p.is_dir()), ROOT.parent / "shared") / "data" / "aero" / \
    "finn_aero_cl_nominal_pd.csv.gz"
AERO_COLUMNS = ("time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle,"
                "pitch_ref=pitch_ref,yaw_ref=yaw_ref")
COLUMNS = ("time=time,Vp=Vp,Vy=Vy,theta=theta,psi=psi,pitch_ref=pitch_ref,yaw_ref=yaw_ref,"
           "pitch_ref_rate=pitch_ref_rate,yaw_ref_rate=yaw_ref_rate")


@pytest.fixture(scope="module")
def rest_log(tmp_path_factory):
    """PID on quanser-heli from rest on its stop, 4 s, with the take-off transition."""
    plant = load_params("quanser-heli")
    law = controller_entry("pid").build(plant.model(), plant.control_period,
                                        rng=np.random.default_rng(0))
    rig = open_rig("sim:", params=plant, initial_state=np.array([plant.rest_pitch, 0, 0, 0]))
    folder = tmp_path_factory.mktemp("rest")
    sink = recorder_for_cli(rrd_path=folder / "heli_rest.rrd", model_params=plant)
    reference = make_reference("paper")
    meta = run_metadata(controller=law, plant=plant, nominal=plant, reference=reference,
                        duration=4.0, rig_uri="sim:", backlash=True, seed=0)
    result = run_closed_loop(law, rig, reference, 4.0, takeoff=TakeOffPlanner(), sink=sink,
                             meta=meta)
    assert not result.stopped_early and result.takeoff_steps > 0
    lg, n = result.log, result.steps
    path = folder / "heli_rest.csv"
    rows = np.column_stack([lg.t[:n], lg.u_sent[:n], lg.state_measured[:n, :2], lg.y_d[:n],
                            lg.yd_dot[:n]])
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "Vp", "Vy", "theta", "psi", "pitch_ref", "yaw_ref",
                    "pitch_ref_rate", "yaw_ref_rate"])
        w.writerows(rows.tolist())
    return path, plant, result


def test_a_log_resting_on_the_stop_starts_the_twin_there(rest_log, tmp_path, capsys):
    path, plant, result = rest_log
    out = tmp_path / "v.json"
    assert main(["validate", str(path), "--params", "quanser-heli", "--controller", "pid",
                 "--columns", COLUMNS, "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["initial_state"][0] == pytest.approx(plant.rest_pitch, abs=2e-3)
    st = s["start"]
    assert st["twin_rests_with_rig"] is True and st["plant_rest_pitch_rad"] == plant.rest_pitch
    assert st["twin_pose_rad"] == pytest.approx(st["rig_pose_rad"], abs=1e-9)
    for ax in ("pitch", "yaw"):   # against the reference the rig followed, transition and all
        assert s["axes"][ax]["angle_fit_pct"] > 99.9
    assert "WARNING" not in capsys.readouterr().out


def test_a_log_zeroed_at_rest_is_called_out(rest_log, tmp_path, capsys):
    path, plant, _ = rest_log
    lines = path.read_text().splitlines()
    head, rows = lines[0], [list(map(float, r.split(","))) for r in lines[1:]]
    shifted = tmp_path / "zeroed.csv"
    with shifted.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head.split(","))
        for r in rows:   # pitch angle and reference relative to the rest pose
            r[3] -= plant.rest_pitch
            r[5] -= plant.rest_pitch
            w.writerow(r)
    out = tmp_path / "v.json"
    code = main(["validate", str(shifted), "--params", "quanser-heli", "--controller", "pid",
                 "--columns", COLUMNS, "--summary", str(out)])
    assert code in (0, 1)
    s = json.loads(out.read_text())
    assert s["initial_state"][0] == pytest.approx(0.0, abs=2e-3)
    assert s["start"]["twin_rests_with_rig"] is False
    assert s["start"]["rest_drift_rad"][0] > math.radians(5.0)   # it falls towards its stop
    assert "WARNING: the twin does not rest where the rig rested" in capsys.readouterr().out


def test_the_aero_log_rests_hanging_with_the_rig(tmp_path, monkeypatch):
    if not AERO_LOG.exists():
        pytest.skip("../shared/data is absent")
    import gzip
    import sys

    monkeypatch.syspath_prepend(str(EXAMPLES))
    with gzip.open(AERO_LOG, "rt") as fh:
        rows = list(csv.reader(fh))
    short = tmp_path / "finn_6s.csv"
    with short.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows[:3001])
    out = tmp_path / "v.json"
    assert main(["validate", str(short), "--params",
                 str(ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"),
                 "--controller", "aero_pd_plugin:AeroPD", "--no-backlash",
                 "--columns", AERO_COLUMNS, "--summary", str(out)]) == 0
    st = json.loads(out.read_text())["start"]
    assert st["at_rest"] is True and st["rest_s"] == pytest.approx(5.0, abs=0.01)
    assert st["twin_rests_with_rig"] is True
    sys.modules.pop("aero_pd_plugin", None)


def test_a_recording_that_took_off_reports_the_transition_apart(rest_log, tmp_path, capsys):
    """The project's own recording of that run (.rrd: its followed reference and how many
    steps the take-off took): validate reports the transition and the scenario apart."""
    path, plant, result = rest_log
    out = tmp_path / "v.json"
    assert main(["validate", str(path.with_suffix(".rrd")), "--params", "quanser-heli",
                 "--controller", "pid", "--summary", str(out)]) == 0
    s = json.loads(out.read_text())
    tk = s["takeoff"]
    assert tk["samples"] == result.takeoff_steps
    assert tk["duration_s"] == pytest.approx(result.takeoff_steps * plant.control_period)
    assert s["start"]["twin_rests_with_rig"] is True
    for ax in ("pitch", "yaw"):
        assert tk["axes"][ax]["angle_fit_pct"] > 99.9
        assert tk["scenario_axes"][ax]["angle_fit_pct"] > 99.9
    assert "the rig took off from rest: a transition of" in capsys.readouterr().out
