"""The rerun recorder: exact round-trip, valid files, blueprint, 3D rig, nothing lost on a stop."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rrc

from controllers import ConstraintBreach, Reference, make_controller, make_reference
from controllers.references import Step
from twin.hal import open_rig
from twin.loop import RunResult, run_closed_loop
from twin.model_builder import build_model
from twin.params import HeliParams, load_params
from twin.recording import (
    TIME,
    RecordingError,
    default_blueprint,
    recorder_for_cli,
    signal_columns,
)
from twin.replay import load_recording
from twin.rig_geometry import rig_geometry
from twin.scenario import run_metadata

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def record(path: Path, duration: float, *, controller=None, reference=None,
           chunk_rows: int = 250) -> RunResult:
    """A short paper-preset run on the twin, recorded to ``path``."""
    plant = load_params("paper")
    if controller is None:
        controller = make_controller("annibocc", plant.model(), plant.control_period,
                                     rng=np.random.default_rng(0))
    reference = reference or make_reference("paper")
    rig = open_rig("sim:", params=plant, backlash=True)
    meta = run_metadata(controller=controller, plant=plant, nominal=plant, reference=reference,
                        duration=duration, rig_uri="sim:", backlash=True, seed=0)
    sink = recorder_for_cli(rrd_path=path, model_params=plant, chunk_rows=chunk_rows)
    return run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta)


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=60, check=False)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, RunResult]:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    return path, record(path, 1.0)


def test_every_signal_round_trips_exactly(run):
    path, result = run
    rec = load_recording(path)
    lg = result.log
    assert rec.n == lg.n == 1000
    np.testing.assert_array_equal(rec.steps, np.arange(lg.n))
    expected = signal_columns(lg, 0, lg.n, np.asarray(result.meta["k_a"]))
    assert set(expected) == set(rec.signals)
    for name, values in expected.items():
        np.testing.assert_array_equal(rec.signals[name], values, err_msg=name)
    # the raw buffers too: the four-vectors, every diagnostic and flag
    np.testing.assert_array_equal(rec.state("true"), lg.state_true[: lg.n])
    np.testing.assert_array_equal(rec.state("measured"), lg.state_measured[: lg.n])
    np.testing.assert_array_equal(rec.pair("/input/{ax}/tau"), lg.tau[: lg.n])
    for name, arr in lg.diagnostics.items():
        got = (rec.signal(f"/controller/{name}") if arr.ndim == 1
               else rec.pair(f"/controller/{name}/{{ax}}"))
        np.testing.assert_array_equal(got, arr[: lg.n], err_msg=name)
    for name, arr in lg.flags.items():
        np.testing.assert_array_equal(rec.signal(f"/flags/{name}"), arr[: lg.n])
    np.testing.assert_array_equal(rec.time_s, np.round(lg.t[: lg.n] * 1e9) * 1e-9)
    assert np.all(np.isfinite(rec.pair("/input/{ax}/tau")))  # last period's tau filled too


def test_metadata_rebuilds_the_plant(run):
    path, result = run
    rec = load_recording(path)
    assert rec.meta == result.meta
    assert rec.plant() == load_params("paper")
    assert HeliParams.from_dict(rec.meta["nominal"]) == load_params("paper")
    for key in ("controller", "controller_settings", "reference", "seed", "version",
                "git_commit", "k_a", "backlash", "rig"):
        assert key in rec.meta
    assert rec.outcome["stop_reason"] == "completed" and rec.outcome["steps"] == 1000


def test_rerun_rrd_verify_accepts_the_file(run):
    out = verify(run[0])
    assert out.returncode == 0, out.stdout + out.stderr


def test_default_blueprint_is_stored_and_names_every_panel(run):
    reader = rrc.RrdReader(run[0])
    (bp,) = reader.blueprints()
    names = {}
    for chunk in reader.stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            names[rb.column("ViewBlueprint:display_name").to_pylist()[-1][0]] = \
                rb.column("ViewBlueprint:class_identifier").to_pylist()[-1][0]
    assert names["rig"] == "3D"
    for ax in ("pitch", "yaw"):
        assert names[f"{ax} tracking [rad]"] == "TimeSeries"
        assert names[f"{ax} error z1 with ±k_a [rad]"] == "TimeSeries"
        assert names[f"{ax} u_d vs tau [V]"] == "TimeSeries"
    assert {"controller internals", "|z1|/k_a", "timing [s]"} <= set(names)
    default_blueprint().save("heli2dof", run[0].with_suffix(".rbl"))  # also a standalone .rbl
    assert run[0].with_suffix(".rbl").stat().st_size > 0


def test_bounds_are_k_a_around_the_reference(run):
    path, result = run
    rec = load_recording(path)
    k_a = np.asarray(result.meta["k_a"])
    np.testing.assert_allclose(rec.pair("/bounds/{ax}/upper") - rec.pair("/reference/{ax}"),
                               np.broadcast_to(k_a, (rec.n, 2)), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rec.pair("/error/{ax}/lower"), np.broadcast_to(-k_a, (rec.n, 2)))


def test_3d_rig_comes_from_the_mjcf_and_moves_every_step(run):
    geom = rig_geometry(build_model(load_params("paper")))
    names = {g.name for b in geom.bodies for g in b.geoms} | {g.name for g in geom.world_geoms}
    assert {"base", "yaw_shaft", "pitch_body", "front_rotor", "back_rotor"} <= names
    rows: dict[str, int] = {}
    static: set[str] = set()
    for chunk in rrc.RrdReader(run[0]).stream().to_chunks():
        if chunk.entity_path.startswith("/rig"):
            if chunk.is_static:
                static.add(chunk.entity_path)
            elif TIME in chunk.timeline_names:
                rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/rig/yaw_frame"] == rows["/rig/yaw_frame/pitch_body"] == 1000
    assert rows["/rig/yaw_frame/pitch_body/thrust/front_rotor"] == 1000
    assert {"/rig/base", "/rig/yaw_shaft", "/rig/yaw_frame/pitch_body/front_rotor"} <= static


class _FailsAt:
    """A controller that raises an unexpected error at step ``k``."""

    def __init__(self, inner, k: int) -> None:
        self.inner, self.k, self.calls = inner, k, 0
        self.name, self.dt = inner.name, inner.dt

    def reset(self) -> None:
        self.inner.reset()
        self.calls = 0

    def compute(self, t: float, x: np.ndarray, ref: Reference):
        if self.calls == self.k:
            raise RuntimeError("injected failure")
        self.calls += 1
        return self.inner.compute(t, x, ref)

    def describe(self):
        return self.inner.describe()


def test_exception_mid_run_leaves_a_valid_truncated_recording(tmp_path):
    plant = load_params("paper")
    inner = make_controller("annibocc", plant.model(), plant.control_period)
    path = tmp_path / "exc.rrd"
    with pytest.raises(RuntimeError, match="injected"):
        record(path, 1.0, controller=_FailsAt(inner, 300))
    assert verify(path).returncode == 0
    rec = load_recording(path)
    assert rec.n == 300
    assert "injected failure" in rec.outcome["stop_reason"]
    assert np.all(np.isfinite(rec.state("true")))


def test_breach_leaves_a_valid_recording_up_to_the_stop(tmp_path):
    plant = load_params("paper")
    controller = make_controller("annibocc", plant.model(), plant.control_period)
    path = tmp_path / "breach.rrd"
    result = record(path, 1.0, controller=controller, reference=Step(amplitude=(0.5, 0.0), t0=0.3))
    assert isinstance(result.error, ConstraintBreach)
    assert verify(path).returncode == 0
    rec = load_recording(path)
    assert rec.n == result.log.n == 300 and rec.outcome["stopped_early"]
    assert "breach" in rec.outcome["stop_reason"]


def test_ctrl_c_mid_run_leaves_a_valid_truncated_recording(tmp_path):
    path = tmp_path / "sigint.rrd"
    cmd = [sys.executable, "-m", "twin.cli", "simulate", "--duration", "120", "--rrd",
           str(path), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.stat().st_size > 300_000:  # a few chunks are in
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert "Traceback" not in err
    v = verify(path)
    assert v.returncode == 0, v.stdout + v.stderr
    rec = load_recording(path)
    assert 0 < rec.n < 120_000
    assert rec.outcome["stop_reason"] == "interrupted"
    np.testing.assert_array_equal(rec.steps, np.arange(rec.n))  # nothing lost before the stop


def test_recorder_needs_a_destination():
    with pytest.raises(RecordingError):
        recorder_for_cli(rrd_path=None)
