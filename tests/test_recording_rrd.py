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

from controllers import ConstraintBreach, ControlOutput, Reference, make_controller, make_reference
from controllers.references import Step
from twin.hal import open_rig
from twin.hal.base import StateSample
from twin.plant.model_builder import build_model
from twin.plant.params import HeliParams, load_params
from twin.recording.recorder import (
    RIG_EVERY,
    SCHEMA,
    TIME,
    Recorder,
    RecordingError,
    default_blueprint,
    entity_layout,
    recorder_for_cli,
    signal_columns,
)
from twin.recording.replay import load_recording
from twin.recording.rig_geometry import _hinge_quats, _xyzw, rig_geometry
from twin.recording.schema import META_LAYOUT, META_RUN
from twin.run.loop import RunResult, run_closed_loop
from twin.run.runlog import RunLog
from twin.run.scenario import run_metadata

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def record(path: Path, duration: float, *, controller=None, reference=None,
           chunk_rows: int = 250, keep_log: bool = True) -> RunResult:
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
    return run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta,
                           keep_log=keep_log)


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=60, check=False)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, RunResult]:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    return path, record(path, 1.0)


def test_a_streamed_run_records_what_a_kept_one_does(run, tmp_path, monkeypatch):
    """A run log that keeps no chunks (128 rows each here, the recorder's sends of 250 rows
    cross them) records the same signals and summary as one that keeps the run."""
    import twin.run.runlog as runlog_mod

    monkeypatch.setattr(runlog_mod, "CHUNK_ROWS", 128)
    path, kept = run
    streamed = record(tmp_path / "streamed.rrd", 1.0, keep_log=False)
    a, b = load_recording(path), load_recording(tmp_path / "streamed.rrd")
    assert b.n == a.n == 1000 and b.layout == a.layout
    for name, values in a.signals.items():
        if not name.startswith("/timing"):   # compute and loop times differ run to run
            np.testing.assert_array_equal(b.signals[name], values, err_msg=name)
    sa, sb = a.outcome["summary"], b.outcome["summary"]
    for key in ("rms_error_rad", "max_abs_error_rad", "input_total_variation", "max_abs_tau"):
        np.testing.assert_allclose(sb[key], sa[key], rtol=1e-12, err_msg=key)
    assert sb["constraint_breaches"] == sa["constraint_breaches"] == 0
    assert streamed.log.held_chunks == 1 and verify(tmp_path / "streamed.rrd").returncode == 0


def test_a_long_runs_file_without_footer_reads_as_finished(tmp_path, caplog, capfd):
    """A run planned longer than FOOTER_MAX_S is written without an RRD footer (its chunk
    manifest would grow with the run): the file is valid and replay reads it as finished
    (its stop record is there), without the killed-writer warning."""
    import logging

    from twin.recording.recorder import FOOTER_MAX_S

    assert FOOTER_MAX_S < 3600.0
    plant = load_params("paper")
    controller = make_controller("pid", plant.model(), plant.control_period)
    reference = make_reference("paper")
    meta = run_metadata(controller=controller, plant=plant, nominal=plant, reference=reference,
                        duration=0.3, rig_uri="sim:", backlash=True, seed=0)
    path = tmp_path / "long.rrd"
    capfd.readouterr()
    with caplog.at_level(logging.INFO, logger="twin.recording.recorder"):
        sink = recorder_for_cli(rrd_path=path, model_params=plant, footer=False)
    # rerun's own multi-line WARN ("write_footer=false ... LazyStore may not work") is
    # not what the user sees: our one line says it, in our log
    err = capfd.readouterr().err
    assert "write_footer" not in err and "LazyStore" not in err, err
    said = [r.getMessage() for r in caplog.records if r.name == "twin.recording.recorder"]
    assert len(said) == 1 and "without an RRD footer" in said[0] and "--repair" in said[0]
    run_closed_loop(controller, open_rig("sim:", params=plant, backlash=True), reference, 0.3,
                    sink=sink, meta=meta, keep_log=False)
    assert "Missing RRD footer" in verify(path).stderr   # the one thing verify misses
    with caplog.at_level(logging.INFO, logger="twin.recording.replay"):
        rec = load_recording(path)
    assert rec.n == 300 and not rec.unfinished and rec.outcome["steps"] == 300
    assert "no RRD footer (a long run" in caplog.text and "unfinished" not in caplog.text
    from twin.recording.replay import repair_recording

    assert verify(repair_recording(path, tmp_path / "with_footer.rrd")).returncode == 0


def test_a_file_of_the_previous_layout_reads_the_same(run, tmp_path, monkeypatch):
    """A heli2dof.recording/2 file (every SI series in its entity's rows, no stored_json),
    written here by the recorder with its /3 economies undone, reads back as the /3 file of
    the same run: the same signals, bit for bit."""
    import twin.recording.recorder as recorder_mod
    from twin.recording.display import display_keys, with_display
    from twin.recording.schema import SCHEMA_2

    monkeypatch.setattr(recorder_mod, "SCHEMA", SCHEMA_2)
    monkeypatch.setattr(recorder_mod, "stored_layout", lambda layout: dict(layout))
    monkeypatch.setattr(recorder_mod, "logged_layout",
                        lambda layout, recipe, stored=None: with_display(layout, recipe))
    monkeypatch.setattr(recorder_mod, "logged_display", lambda _, recipe: display_keys(recipe))
    old = tmp_path / "v2.rrd"
    record(old, 1.0)
    monkeypatch.undo()
    a, b = load_recording(run[0]), load_recording(old)
    assert b.n == a.n and b.layout == a.layout and list(b.signals) == list(a.signals)
    for name, values in a.signals.items():
        if not name.startswith("/timing"):   # compute and loop times differ run to run
            np.testing.assert_array_equal(b.signals[name], values, err_msg=name)
    tags = {c.entity_path: c.to_record_batch().column("schema").to_pylist()[-1][0]
            for c in rrc.RrdReader(old).stream().to_chunks()
            if c.is_static and "schema" in c.to_record_batch().schema.names}
    assert set(tags.values()) == {SCHEMA_2}
    assert _display_block(old, "/tracking/pitch").shape[1] == 5 + 4   # bounds stored


def test_a_file_of_layout_3_reads_the_same(run, tmp_path, monkeypatch):
    """A heli2dof.recording/3 file (the display series after the stored ones in the hosts'
    rows, every step), written here by the recorder with no display entities, reads back
    as the /4 file of the same run: the same signals, bit for bit."""
    import twin.recording.display as display_mod
    import twin.recording.recorder as recorder_mod
    from twin.recording.schema import SCHEMA_3

    monkeypatch.setattr(recorder_mod, "SCHEMA", SCHEMA_3)
    monkeypatch.setattr(display_mod, "DISPLAY_HOSTS", {})
    old = tmp_path / "v3.rrd"
    record(old, 1.0)
    monkeypatch.undo()
    a, b = load_recording(run[0]), load_recording(old)
    assert b.n == a.n and b.layout == a.layout and list(b.signals) == list(a.signals)
    for name, values in a.signals.items():
        if not name.startswith("/timing"):   # compute and loop times differ run to run
            np.testing.assert_array_equal(b.signals[name], values, err_msg=name)
    assert "/display" not in _logged(old)
    tracking = _display_block(old, "/tracking/pitch")   # true, measured, y_d; 4 in degrees
    assert tracking.shape == (b.n, 3 + 4)
    np.testing.assert_array_equal(tracking[:, 3], b.signal("/tracking/pitch:measured")
                                  * (180.0 / np.pi))


def test_a_file_of_the_six_entities_before_reads_the_same(run, tmp_path, monkeypatch):
    """A /4 file written before the axes' series joined /run (each axis's in /<ax>, its
    degrees in /display/<ax>) reads back as the file of today's hosts: the reader takes
    the hosts from stored_json, whatever they are."""
    import twin.recording.blueprint as blueprint_mod
    import twin.recording.display as display_mod
    import twin.recording.schema as schema_mod

    hosted = {**schema_mod.HOSTED, **{f"{family}/{ax}": f"/{ax}" for ax in ("pitch", "yaw")
                                      for family in ("/tracking", "/rate", "/error", "/input")}}
    shown = {f"/{ax}": f"/display/{ax}" for ax in ("pitch", "yaw")}
    for mod in (schema_mod, display_mod, blueprint_mod):
        monkeypatch.setattr(mod, "HOSTED", hosted)
        if hasattr(mod, "DISPLAY_HOSTS"):
            monkeypatch.setattr(mod, "DISPLAY_HOSTS", shown)
    old = tmp_path / "six.rrd"
    record(old, 1.0)
    monkeypatch.undo()
    assert {"/pitch", "/yaw", "/display/pitch"} <= set(_logged(old))
    a, b = load_recording(run[0]), load_recording(old)
    assert b.n == a.n and b.layout == a.layout and list(b.signals) == list(a.signals)
    for name, values in a.signals.items():
        if not name.startswith("/timing"):   # compute and loop times differ run to run
            np.testing.assert_array_equal(b.signals[name], values, err_msg=name)


def test_a_run_longer_than_its_first_blueprint_time_gets_two(tmp_path, monkeypatch):
    """The first blueprint goes with the first rows sent FIRST_BLUEPRINT_S after the start
    (a writer killed later leaves a laid-out file); the final one follows at the stop."""
    import twin.recording.recorder as recorder_mod

    monkeypatch.setattr(recorder_mod, "FIRST_BLUEPRINT_S", 0.0)
    path = tmp_path / "two.rrd"
    record(path, 0.3)
    assert len(rrc.RrdReader(path).blueprints()) == 2


def test_every_signal_round_trips_exactly(run):
    path, result = run
    rec = load_recording(path)
    lg = result.log
    assert rec.n == lg.n == 1000
    np.testing.assert_array_equal(rec.steps, np.arange(lg.n))
    assert rec.layout == entity_layout(lg)
    expected = signal_columns(lg, 0, lg.n, np.asarray(result.meta["k_a"]))
    assert list(expected) == list(rec.signals)  # same names, same (layout) order
    for name, values in expected.items():
        np.testing.assert_array_equal(rec.signals[name], values, err_msg=name)
    # the raw buffers too: the four-vectors, every diagnostic and flag
    np.testing.assert_array_equal(rec.state("true"), lg.state_true[: lg.n])
    np.testing.assert_array_equal(rec.state("measured"), lg.state_measured[: lg.n])
    np.testing.assert_array_equal(rec.pair("/tracking/{ax}:y_d"), lg.y_d[: lg.n])
    np.testing.assert_array_equal(rec.pair("/rate/{ax}:y_d"), lg.yd_dot[: lg.n])
    np.testing.assert_array_equal(rec.entity("/reference/accel"), lg.yd_ddot[: lg.n])
    for key in ("u_d", "u_sent", "tau"):
        np.testing.assert_array_equal(rec.pair(f"/input/{{ax}}:{key}"),
                                      getattr(lg, key)[: lg.n], err_msg=key)
    np.testing.assert_array_equal(rec.pair("/error/{ax}:z1"),
                                  lg.state_measured[: lg.n, :2] - lg.y_d[: lg.n])
    for name, arr in lg.diagnostics.items():
        got = (rec.signal(f"/controller:{name}") if arr.ndim == 1
               else rec.pair(f"/controller/{{ax}}:{name}"))
        np.testing.assert_array_equal(got, arr[: lg.n], err_msg=name)
    for name, arr in lg.flags.items():
        np.testing.assert_array_equal(rec.signal(f"/flags:{name}"), arr[: lg.n])
    np.testing.assert_array_equal(rec.signal("/timing:compute_s"), lg.compute_s[: lg.n])
    np.testing.assert_array_equal(rec.signal("/timing:period_s"), lg.period_s[: lg.n])
    np.testing.assert_array_equal(rec.signal("/loop:t"), lg.t[: lg.n])
    np.testing.assert_array_equal(rec.signal("/loop:seq"), lg.seq[: lg.n])
    np.testing.assert_array_equal(rec.time_s, np.round(lg.t[: lg.n] * 1e9) * 1e-9)
    assert np.all(np.isfinite(rec.pair("/input/{ax}:tau")))  # last period's tau filled too


def test_few_multi_series_entities_with_stable_paths(run):
    rec = load_recording(run[0])
    assert rec.layout["/tracking/pitch"] == ("true", "measured", "y_d", "upper", "lower")
    assert rec.layout["/rate/yaw"] == ("true", "measured", "y_d")
    assert rec.layout["/error/yaw"] == ("z1", "upper", "lower")
    assert rec.layout["/input/pitch"] == ("u_d", "u_sent", "tau")
    assert rec.layout["/reference/accel"] == ("pitch", "yaw")
    assert rec.layout["/controller"] == ("w_norm", "V", "V_w")
    assert rec.layout["/controller/pitch"] == rec.layout["/controller/yaw"] == (
        "z1", "z2", "alpha", "alpha_dot", "v", "nn_output", "z1_over_ka")
    assert {"armed", "saturated", "watchdog"} <= set(rec.layout["/flags"])
    assert rec.layout["/timing"] == ("compute_s", "period_s")
    assert rec.layout["/loop"] == ("t", "seq")
    assert len(rec.layout) == 15
    scalar_entities = {c.entity_path for c in rrc.RrdReader(run[0]).stream().to_chunks()
                       if not c.is_static
                       and "Scalars:scalars" in c.to_record_batch().schema.names}
    # the file holds one entity of stored series (each entity row costs a row id and both
    # timelines): every series of the run in /run's rows, the controller's too; the
    # viewer's degrees in /display, every 10th step (/4)
    assert scalar_entities == {"/run", "/display"}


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


def _blueprint_rows(path: Path) -> tuple[dict[str, str], set[str]]:
    """(view display name -> class, every view query) of the file's one blueprint."""
    reader = rrc.RrdReader(path)
    # one: a run that ends within FIRST_BLUEPRINT_S gets only the one at the finish
    (bp,) = reader.blueprints()
    names, queries = {}, set()
    for chunk in reader.stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            names[rb.column("ViewBlueprint:display_name").to_pylist()[-1][0]] = \
                rb.column("ViewBlueprint:class_identifier").to_pylist()[-1][0]
        if "ViewContents:query" in rb.schema.names:
            queries.update(q for row in rb.column("ViewContents:query").to_pylist() for q in row)
    return names, queries


def test_default_blueprint_is_stored_and_names_every_panel(run):
    names, queries = _blueprint_rows(run[0])
    assert names["rig (thrust arrows: red Vp, blue Vy)"] == "3D"
    assert names["results"] == "TextDocument"
    for ax in ("pitch", "yaw"):  # angles in the display unit, the unit in every title
        assert names[f"{ax} tracking [deg]"] == "TimeSeries"
        assert names[f"{ax} error z1 = measured − y_d [deg]"] == "TimeSeries"
        assert names[f"{ax} input: u_d, u_sent, tau [V]"] == "TimeSeries"
    assert names["z1 / k_a, both axes [1]: ±1 is the constraint"] == "TimeSeries"
    # ANNIBOCC's internals by family, one tab each; rates, flags and timing as tabs
    assert {"errors, α [rad/s]", "barrier [1]", "adaptive [1]", "NN, α̇ [rad/s²]",
            "terms [V]", "rates [deg/s]", "flags [0/1]", "timing [s]"} <= set(names)
    for entity in ("/run", "/display"):   # the file's entities (schema.HOSTED)
        assert any(entity in q for q in queries), (entity, queries)
    default_blueprint().save("heli2dof", run[0].with_suffix(".rbl"))  # also a standalone .rbl
    assert run[0].with_suffix(".rbl").stat().st_size > 0


def _blueprint_chunks(path: Path) -> list[tuple[str, dict[str, list]]]:
    """(entity path, columns) of each chunk of a blueprint file, the values of the
    id-valued columns left out."""
    reader = rrc.RrdReader(path)
    (bp,) = reader.blueprints()
    out = []
    for chunk in reader.stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        cols = {n: (None if n.startswith(("ActiveVisualizers", "ViewportBlueprint",
                                          "ContainerBlueprint"))
                    else rb.column(n).to_pylist())
                for n in rb.schema.names if ":" in n}
        out.append((str(chunk.entity_path), cols))
    return out


def _by_path(chunks: list[tuple[str, dict[str, list]]]) -> list[tuple[str, str]]:
    """Every path's columns (its chunks merged), the path's UUIDs blanked (they are drawn
    anew for every blueprint), sorted: comparable between two builds of one blueprint."""
    import re

    merged: dict[str, dict[str, list]] = {}
    for entity, cols in chunks:
        merged.setdefault(entity, {}).update(cols)
    return sorted((re.sub(r"[0-9a-f]{8}-[0-9a-f-]{27}", "ID", e), repr(sorted(c.items())))
                  for e, c in merged.items())


def test_a_blueprint_override_is_one_chunk_with_rerun_s_components(tmp_path, monkeypatch):
    """An override's instruction and components go in one row (rerun 0.41 logs two, each a
    chunk): per blueprint path the same columns and values as rerun's own logging."""
    import rerun.blueprint as rrb

    import twin.recording.blueprint as bp_mod

    ours = tmp_path / "ours.rbl"
    bp_mod.default_blueprint().save("heli2dof", ours)
    monkeypatch.setattr(bp_mod._TimeSeriesView, "_log_visualizer_like",
                        rrb.TimeSeriesView._log_visualizer_like)
    theirs = tmp_path / "theirs.rbl"
    bp_mod.default_blueprint().save("heli2dof", theirs)
    a, b = _blueprint_chunks(ours), _blueprint_chunks(theirs)
    overrides = [e for e, cols in a if "VisualizerInstruction:visualizer_type" in cols]
    assert len(overrides) >= 10 and len(set(overrides)) == len(overrides)
    assert len({e for e, _ in a}) == len(a)    # one chunk a path
    assert len(b) - len(a) == len(overrides)   # rerun's: two chunks an override
    assert _by_path(a) == _by_path(b)


def _static_styles(path: Path) -> dict[str, dict[str, list]]:
    out: dict[str, dict[str, list]] = {}
    for chunk in rrc.RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        if chunk.is_static and "SeriesLines:names" in rb.schema.names:
            out[chunk.entity_path] = {c.split(":", 1)[1]: rb.column(c).to_pylist()[-1]
                                      for c in rb.schema.names if c.startswith("SeriesLines:")}
    return out


def _display_block(path: Path, entity: str) -> np.ndarray:
    """(N, S) values of a file entity's rows as logged (stored and display series), in step
    order; an SI entity of a /3 file: its columns of its host's rows, in row order."""
    from twin.recording.schema import HOSTED, split_key

    logged = _logged(path) if entity in HOSTED else {}
    if entity in HOSTED and HOSTED[entity] in logged:
        host = HOSTED[entity]
        cols = [j for j, k in enumerate(logged[host]) if split_key(host, k)[0] == entity]
        return _display_block(path, host)[:, cols]
    return _rows(path, entity)[1]


def _rows(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, (N, S) values) of a file entity's rows, in step order."""
    parts = []
    for chunk in rrc.RrdReader(path).stream().to_chunks():
        if chunk.entity_path == entity and not chunk.is_static:
            rb = chunk.to_record_batch()
            steps = rb.column("step").to_numpy()
            rows = np.array(rb.column("Scalars:scalars").to_pylist(), dtype=float)
            parts.append((steps, rows))
    steps = np.concatenate([s for s, _ in parts])
    order = np.argsort(steps)
    return steps[order], np.concatenate([r for _, r in parts])[order]


def _logged(path: Path) -> dict[str, tuple[str, ...]]:
    """File entity -> the series its rows hold (stored, then display), from /meta/layout."""
    import json

    for chunk in rrc.RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        if chunk.entity_path == META_LAYOUT and "stored_json" in rb.schema.names:
            stored = json.loads(rb.column("stored_json").to_pylist()[-1][0])
            shown = json.loads(rb.column("display_json").to_pylist()[-1][0])
    return {e: (*stored.get(e, ()), *shown.get(e, ())) for e in {**stored, **shown}}


def test_series_are_named_for_the_legend(run):
    styles = _static_styles(run[0])
    logged = _logged(run[0])
    names = {e: dict(zip(logged[e], st["names"], strict=True)) for e, st in styles.items()
             if e in logged}
    # the angle plots draw the display series; the SI ones, hidden there, share one legend
    # entry (the viewer gives a name one visibility: a shared name would hide the copy too)
    si = "SI values [rad]"
    yaw = pitch = {**names["/run"], **names["/display"]}   # /4: the degrees in their own rows
    assert [yaw[f"/tracking/yaw:{k}"] for k in ("true", "measured", "y_d", "measured_deg",
                                                "y_d_deg", "upper_deg", "lower_deg")] == \
        [si] * 3 + ["measured", "y_d", "y_d ± k_a", "y_d ± k_a"]
    assert [pitch[f"/error/pitch:{k}"] for k in ("z1_deg", "z1_ka", "ka_upper")] == \
        ["z1", "pitch z1/k_a", "±1 = k_a"]
    assert yaw["/error/yaw:z1_ka"] == "yaw z1/k_a"
    assert names["/run"]["/controller/yaw:alpha"] == "alpha yaw"
    assert [yaw[f"/rate/yaw:{k}"] for k in ("true", "y_d", "true_deg", "y_d_deg")] == \
        ["SI values [rad/s]"] * 2 + ["true", "y_d rate"]
    assert names["/run"]["/reference/accel:pitch"] == "y_d accel pitch"
    assert set(names) == set(logged)


def test_inputs_and_internals_aggregate_by_min_max(run):
    """Chattering and peaks survive any zoom: samples sharing a pixel keep min and max."""
    from twin.recording.blueprint import MIN_MAX, panels

    styles = _static_styles(run[0])
    minmax = 5  # rerun.components.AggregationPolicy.MinMax
    # a host of both kinds (/run: angles, inputs, internals) has none; its panels override it
    assert "aggregation_policy" not in styles["/run"] and minmax == 5
    by_name = {p.name: p for place in panels(_logged(run[0])).values() for p in place}
    for name, p in by_name.items():
        shows = {e for e, _ in p.visible} | set(p.contents)
        if any(w in name for w in ("input", "error z1", "z1 / k_a", "flags", "timing",
                                   "errors", "barrier", "adaptive", "NN", "terms")):
            assert p.policy == MIN_MAX, name
        elif "tracking" in name or "rates" in name:
            assert p.policy is None, name
        assert shows, name
    # in the file: every panel that shows a part of /run (inputs, internals, flags, timing)
    # overrides its aggregation to min/max (the host itself has none)
    run_overrides = [cols for entity, cols in _blueprint_chunks(run[0])
                     if "/overrides/run/" in entity and "SeriesLines:visible_series" in cols]
    assert len(run_overrides) >= 8, len(run_overrides)
    for cols in run_overrides:
        assert cols.get("SeriesLines:aggregation_policy") == [[minmax]], cols
    # u_d drawn wide under a thin u_sent: on the twin they are equal, and both show
    widths = dict(zip(_logged(run[0])["/run"], styles["/run"]["widths"], strict=True))
    assert widths["/input/pitch:u_d"] > 2 * widths["/input/pitch:u_sent"]


def test_display_series_are_the_si_signals_in_degrees_and_stay_out_of_the_export(run):
    """The viewer's degrees ride in /display/<ax> (layout /4), every DISPLAY_EVERY-th step
    and the last one; the file names them (/meta/layout display_json), the reader and the
    export see only SI."""
    from twin.recording.recorder import DISPLAY_EVERY

    path, result = run
    rec = load_recording(path)
    deg = 180.0 / np.pi
    k_a = np.asarray(result.meta["k_a"])
    logged = _logged(path)
    # the hosts hold the stored SI series only: measured, true, y_d (the run log's column
    # order; bounds rebuilt on read)
    assert [k for k in logged["/run"] if k.startswith("/tracking/pitch")] == [
        "/tracking/pitch:measured", "/tracking/pitch:true", "/tracking/pitch:y_d"]
    assert _display_block(path, "/tracking/pitch").shape[1] == 3
    for i, ax in enumerate(("pitch", "yaw")):
        steps, rows = _rows(path, "/display")
        np.testing.assert_array_equal(
            steps, np.append(np.arange(0, rec.n, DISPLAY_EVERY), rec.n - 1))
        keys = logged["/display"]
        assert len(keys) == rows.shape[1] == 2 * (4 + 3 + 4)
        col = {k: rows[:, j] for j, k in enumerate(keys)}

        def si(name: str) -> np.ndarray:
            return rec.signal(name)[steps]   # noqa: B023 (steps of this axis)

        for key in ("measured", "y_d", "upper", "lower"):
            np.testing.assert_array_equal(col[f"/tracking/{ax}:{key}_deg"],
                                          si(f"/tracking/{ax}:{key}") * deg)
        for key in ("true", "measured", "y_d"):
            np.testing.assert_array_equal(col[f"/rate/{ax}:{key}_deg"],
                                          si(f"/rate/{ax}:{key}") * deg)
        np.testing.assert_array_equal(col[f"/error/{ax}:z1_deg"], si(f"/error/{ax}:z1") * deg)
        np.testing.assert_array_equal(col[f"/error/{ax}:z1_ka"],
                                      si(f"/error/{ax}:z1") * (1 / k_a[i]))
        assert set(col[f"/error/{ax}:ka_upper"]) == {1.0}
        assert set(col[f"/error/{ax}:ka_lower"]) == {-1.0}
    assert rec.layout["/tracking/pitch"] == ("true", "measured", "y_d", "upper", "lower")
    assert not any("_deg" in name or "z1_ka" in name for name in rec.signals)  # SI only
    assert not any(name.startswith("/display") for name in rec.signals)


def test_results_panel_holds_the_summary_table_stop_and_parameters(run):
    path, result = run
    text = None
    for chunk in rrc.RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/meta/description":
            text = chunk.to_record_batch().column("TextDocument:text").to_pylist()[-1][0]
    rec = load_recording(path)
    summary = rec.outcome["summary"]
    from twin.recording.display import summary_rows

    for label, pitch, yaw in summary_rows(summary):
        assert f"| {label.replace('|', chr(92) + '|')} | {pitch} | {yaw} |" in text
    assert "**stop:** completed" in text and "constraint breaches:** 0" in text
    assert f"**outcome:** {summary['outcome']};" in text
    assert "c1" in text and "paper / paper" in text and "amplitude 10 / 20 deg" in text


def test_bounds_are_k_a_around_the_reference(run):
    path, result = run
    rec = load_recording(path)
    k_a = np.asarray(result.meta["k_a"])
    y_d = rec.pair("/tracking/{ax}:y_d")
    np.testing.assert_array_equal(rec.pair("/tracking/{ax}:upper"), y_d + k_a)
    np.testing.assert_array_equal(rec.pair("/tracking/{ax}:lower"), y_d - k_a)
    np.testing.assert_array_equal(rec.pair("/error/{ax}:upper"), np.broadcast_to(k_a, (rec.n, 2)))
    np.testing.assert_array_equal(rec.pair("/error/{ax}:lower"), np.broadcast_to(-k_a, (rec.n, 2)))


def test_3d_rig_comes_from_the_mjcf_and_follows_the_joint_angles(run):
    path, result = run
    geom = rig_geometry(build_model(load_params("paper")))
    names = {g.name for b in geom.bodies for g in b.geoms} | {g.name for g in geom.world_geoms}
    assert {"base", "yaw_shaft", "pitch_body", "front_rotor", "back_rotor"} <= names
    steps: dict[str, list[np.ndarray]] = {}
    quats: dict[str, list[np.ndarray]] = {}
    static: set[str] = set()
    for chunk in rrc.RrdReader(path).stream().to_chunks():
        if chunk.entity_path.startswith("/rig"):
            if chunk.is_static:
                static.add(chunk.entity_path)
            elif TIME in chunk.timeline_names:
                rb = chunk.to_record_batch()
                steps.setdefault(chunk.entity_path, []).append(rb.column("step").to_numpy())
                if "Transform3D:quaternion" in rb.schema.names:
                    q = rb.column("Transform3D:quaternion").to_pylist()
                    quats.setdefault(chunk.entity_path, []).append(np.array([r[0] for r in q]))
    # every RIG_EVERY-th step and the last one
    expected = np.append(np.arange(0, 1000, RIG_EVERY), 999)
    for entity in ("/rig/yaw_frame", "/rig/yaw_frame/pitch_body",
                   "/rig/yaw_frame/pitch_body/thrust/front_rotor"):
        np.testing.assert_array_equal(np.sort(np.concatenate(steps[entity])), expected)
    assert {"/rig/base", "/rig/yaw_shaft",
            "/rig/yaw_frame/pitch_body/main_rotor/front_rotor"} <= static
    # the hinge rotations are the recorded joint angles (float32)
    body = next(b for b in geom.bodies if b.path == "/rig/yaw_frame/pitch_body")
    order = np.argsort(np.concatenate(steps[body.path]))
    q = np.concatenate(quats[body.path])[order]
    ref = _xyzw(_hinge_quats(body, result.log.state_true[expected, 0]))
    np.testing.assert_allclose(q, ref, atol=1e-6)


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
    cmd = [sys.executable, "-m", "twin.cli.main", "simulate", "--duration", "120", "--rrd",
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


def _fill(lg: RunLog, lo: int, hi: int, rng: np.random.Generator) -> None:
    for k in range(lo, hi):
        x = rng.normal(size=(7, 4))
        sample = StateSample(seq=7 * k, t=1e-3 * k, state=x[0], tau=x[1, :2],
                             true_state=x[2], flags={"armed": True})
        ref = Reference(x[3, :2], x[3, 2:], x[4, :2])
        out = ControlOutput(x[4, 2:], {"w": float(rng.normal()), "e": rng.normal(size=2)})
        lg.put_step(k, 1e-3 * k, sample, ref, out, x[5, :2], 1e-5, 1e-3)


def test_a_flush_period_of_a_fast_simulation_is_one_chunk(tmp_path):
    """The 25 s paper run on the twin finishes about 12 000 steps a flush period: sent in
    one /run chunk (each chunk has a fixed cost), not cut at 8192 rows."""
    import rerun as rr

    path = tmp_path / "fast.rrd"
    stream = rr.RecordingStream("heli2dof")
    stream.save(path)
    recorder = Recorder(stream)
    lg = RunLog(12_001)
    recorder.start({"k_a": [0.1, 0.2]}, lg)
    _fill(lg, 0, 12_001, np.random.default_rng(4))
    recorder.update(12_000)
    recorder.send_pending()
    recorder.finish(RunResult(log=lg, steps=12_001, stopped_early=False,
                              stop_reason="completed", wall_s=0.0, period=1e-3))
    rows = [c.num_rows for c in rrc.RrdReader(path).stream().to_chunks()
            if c.entity_path == "/run" and not c.is_static]
    assert rows == [12_000, 1], rows   # the period's rows, then the last one at the stop


def test_a_flag_or_diagnostic_that_appears_mid_run_is_appended(tmp_path):
    """The layout only grows: a later signal becomes a new series/entity from its chunk on."""
    import rerun as rr

    path = tmp_path / "grow.rrd"
    stream = rr.RecordingStream("heli2dof")
    stream.save(path)
    recorder = Recorder(stream)
    lg = RunLog(400)
    rng = np.random.default_rng(1)
    recorder.start({"k_a": [0.1, 0.2]}, lg)
    _fill(lg, 0, 200, rng)
    recorder.update(200)
    recorder.send_pending()
    first = recorder.layout
    assert first["/flags"] == ("armed",) and "/controller/late" not in first
    _fill(lg, 200, 400, rng)
    lg.flag("late")[300:400] = True
    for k in range(200, 400):   # a scalar and a vector diagnostic appear, and a flag
        lg.put_diagnostics(k, {"w": 0.5, "e": np.ones(2), "late": np.arange(3.0) + k,
                               "w2": float(k)})
    recorder.finish(RunResult(log=lg, steps=400, stopped_early=False, stop_reason="completed",
                              wall_s=0.0, period=1e-3))
    assert verify(path).returncode == 0
    rec = load_recording(path)
    assert rec.layout["/flags"] == ("armed", "late")
    assert rec.layout["/controller/late"] == ("0", "1", "2")
    late = rec.signal("/flags:late")
    assert np.all(np.isnan(late[:200]))          # sent before the flag existed
    np.testing.assert_array_equal(late[200:], lg.flags["late"][200:400])
    np.testing.assert_array_equal(rec.entity("/controller/late")[200:],
                                  lg.diagnostics["late"][200:400])
    assert np.all(np.isnan(rec.entity("/controller/late")[:200]))
    np.testing.assert_array_equal(rec.signal("/controller:w"), lg.diagnostics["w"][:400])
    w2 = rec.signal("/controller:w2")
    assert np.all(np.isnan(w2[:200]))
    np.testing.assert_array_equal(w2[200:], np.arange(200.0, 400.0))
    # in /run's rows the new series follow every series the first rows held (append-only)
    run_keys = _logged(path)["/run"]
    assert set(run_keys[-2:]) == {"/flags:late", "/controller:w2"}, run_keys
    np.testing.assert_array_equal(rec.pair("/controller/{ax}:e"), lg.diagnostics["e"][:400])
    np.testing.assert_array_equal(rec.signal("/loop:seq"), 7.0 * np.arange(400))
    assert rec.meta["k_a"] == [0.1, 0.2]


def test_the_layout_tag_is_the_current_schema(run):
    """The writer tags its metadata and its entity layout with SCHEMA (read back here with
    rerun's own reader; test_replay_offline shows that another tag is refused)."""
    reader = rrc.RrdReader(run[0])
    tags = {}
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        rb = chunk.to_record_batch()
        if chunk.is_static and "schema" in rb.schema.names:
            tags[chunk.entity_path] = rb.column("schema").to_pylist()[-1][0]
    assert tags == {META_RUN: SCHEMA, META_LAYOUT: SCHEMA}


def test_a_real_rig_without_true_state_records_no_true_series(tmp_path):
    import rerun as rr

    path = tmp_path / "rig.rrd"
    stream = rr.RecordingStream("heli2dof")
    stream.save(path)
    recorder = Recorder(stream)
    lg = RunLog(100)
    recorder.start({"k_a": [0.1, 0.2]}, lg)
    _fill(lg, 0, 100, np.random.default_rng(2))
    lg.state_true[:] = np.nan
    recorder.finish(RunResult(log=lg, steps=100, stopped_early=False, stop_reason="completed",
                              wall_s=0.0, period=1e-3))
    rec = load_recording(path)
    assert rec.layout["/tracking/pitch"] == ("measured", "y_d", "upper", "lower")
    assert rec.layout["/rate/yaw"] == ("measured", "y_d")
    assert np.all(np.isnan(rec.state("true")))
    np.testing.assert_array_equal(rec.state("measured"), lg.state_measured[:100])


def test_a_rig_the_model_builder_refuses_is_left_out_but_a_bug_in_it_is_not(tmp_path,
                                                                             monkeypatch, caplog):
    """The 3D rig is a nicety: a parameter set the builder refuses (ValueError) leaves it
    out with a warning; a programming error (AttributeError) is not swallowed."""

    def refuse(self, meta):
        raise ValueError("builder refuses this plant")

    monkeypatch.setattr(Recorder, "_start_rig", refuse)
    path = tmp_path / "norig.rrd"
    with caplog.at_level("WARNING", logger="twin.recording.recorder"):
        result = record(path, 0.1)
    assert not result.stopped_early
    assert "3D rig not recorded" in caplog.text
    assert load_recording(path).n == result.log.n

    def bug(self, meta):
        raise AttributeError("a typo in the rig code")

    monkeypatch.setattr(Recorder, "_start_rig", bug)
    with pytest.raises(AttributeError, match="typo"):
        record(tmp_path / "bug.rrd", 0.1)


def test_a_flush_that_times_out_is_logged_not_raised(tmp_path, monkeypatch, caplog):
    """rerun raises RuntimeError when a flush times out (a slow disk, a viewer gone, seen
    with a gRPC sink to a closed port): closing the recording logs it and goes on."""
    sink = recorder_for_cli(rrd_path=tmp_path / "slow.rrd")

    def times_out(*, timeout_sec):
        raise RuntimeError("Flush timed out - not all log messages were sent")

    monkeypatch.setattr(sink.rec, "flush", times_out)
    with caplog.at_level("WARNING", logger="twin.recording.recorder"):
        sink.close()
    assert "flushing the recording failed" in caplog.text


def test_the_legend_envelope_is_the_min_and_max_of_every_bin_whatever_the_chunks():
    """The streamed run's legend data (``_Envelope``): the NaN-ignoring min and max of every
    ``stride`` rows, the same for any chunking of the rows (real-time sends are ~250 rows)."""
    from twin.recording.recorder import _binned_minmax, _Envelope

    rng = np.random.default_rng(3)
    v = rng.normal(size=(5000, 4))
    v[rng.random(v.shape) < 0.05] = np.nan
    v[:24, 2] = np.nan   # an all-NaN bin stays NaN
    for stride in (12, 208):   # the loop over a bin's rows, and the reduce of long bins
        w = v[:stride * (5000 // stride)].reshape(-1, stride, 4)
        np.testing.assert_array_equal(
            _binned_minmax(w),
            np.stack([np.fmin.reduce(w, axis=1), np.fmax.reduce(w, axis=1)], 1))
    whole = _Envelope(planned_rows=5000, max_bins=400)
    whole.add({"/e": v})
    cuts = np.sort(rng.choice(np.arange(1, 5000), size=30, replace=False))
    chunked = _Envelope(planned_rows=5000, max_bins=400)
    for lo, hi in zip([0, *cuts], [*cuts, 5000], strict=True):
        chunked.add({"/e": v[lo:hi]})
    s = whole.stride
    bins = -(-5000 // s)
    want = np.empty((bins, 2, 4))
    for b in range(bins):
        rows = v[b * s:(b + 1) * s]
        want[b] = np.fmin.reduce(rows, axis=0), np.fmax.reduce(rows, axis=0)
    np.testing.assert_array_equal(whole.data()["/e"], want.reshape(2 * bins, 4))
    np.testing.assert_array_equal(chunked.data()["/e"], want.reshape(2 * bins, 4))


def test_the_display_series_are_made_only_at_the_rows_sent_of_them(tmp_path, monkeypatch):
    """The sender gathers the stored SI series at every row and makes the display copies
    (and the derived series they scale) only at the rows it sends of them, every
    DISPLAY_EVERY-th step and the last one, also when its sends (37 rows here) cross that
    grid; the display rows are then those of the SI signals, and the legends of the display
    panels are placed on those rows."""
    import twin.recording.recorder as recorder_mod

    made = []
    fill = recorder_mod.fill_display

    def counted(blocks, layout, recipe):
        made.append(len(next(iter(blocks.values()))))
        return fill(blocks, layout, recipe)

    monkeypatch.setattr(recorder_mod, "fill_display", counted)
    envelopes = []
    finish = Recorder.finish

    def keep(self, result):
        envelopes.append(self._shown_envelope)
        return finish(self, result)

    monkeypatch.setattr(Recorder, "finish", keep)
    path = tmp_path / "r.rrd"
    record(path, 1.0, chunk_rows=37)
    rec = load_recording(path)
    want = np.append(np.arange(0, rec.n, recorder_mod.DISPLAY_EVERY), rec.n - 1)
    assert sum(made) == len(want) == 101           # not 1000: the rows sent of them
    assert envelopes[0]._rows == len(want)
    steps, rows = _rows(path, "/display")
    np.testing.assert_array_equal(steps, want)
    keys = _logged(path)["/display"]
    col = {k: rows[:, j] for j, k in enumerate(keys)}
    np.testing.assert_array_equal(col["/tracking/yaw:upper_deg"],
                                  rec.signal("/tracking/yaw:upper")[want] * (180.0 / np.pi))
    np.testing.assert_array_equal(col["/error/yaw:z1_deg"],
                                  rec.signal("/error/yaw:z1")[want] * (180.0 / np.pi))


def test_entity_blocks_of_every_kth_row_are_those_rows(run):
    """``entity_blocks(..., step=k)`` is every k-th row of the whole blocks, derived series
    included (the display copies' rows)."""
    from twin.recording.recorder import entity_blocks

    _, result = run
    log = result.log
    k_a = np.asarray(result.meta["k_a"])
    layout = entity_layout(log)
    whole = entity_blocks(log, 3, 997, k_a, layout)
    every = entity_blocks(log, 3, 997, k_a, layout, step=10)
    assert every.keys() == whole.keys()
    for entity, block in whole.items():
        np.testing.assert_array_equal(every[entity], block[::10], err_msg=entity)


def test_results_panel_names_an_outcome_that_is_not_completed() -> None:
    # a run that ran to its end with breaches: "stop: completed" alone would read as success
    from twin.recording.display import summary_markdown

    summary = {"stop_reason": "completed", "stopped_early": False, "duration_s": 8.0,
               "steps": 4000, "constraint_breaches": 3487, "outcome": "breached",
               **{key: [0.1, 0.2] for key in (
                   "k_a", "rms_error_rad", "max_abs_error_rad", "max_error_over_ka",
                   "input_total_variation", "max_abs_u_d", "max_abs_tau")}}
    text = summary_markdown({"controller": "lqr"}, summary)
    assert "**stop:** completed after 8.000 s" in text
    assert "**outcome:** breached; **constraint breaches:** 3487" in text
    del summary["outcome"]   # a recording made before outcomes: no outcome, no error
    assert "**outcome:**" not in summary_markdown({"controller": "lqr"}, summary)
