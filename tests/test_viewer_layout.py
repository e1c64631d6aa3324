"""What a person reads: display unit, legend places, 3D camera and arrows, run comparison."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun.blueprint as rrb
import rerun.chunk as rrc

from twin.cli.main import main as heli2dof
from twin.plant.model_builder import build_model
from twin.plant.params import PRESET_NAMES, load_params
from twin.recording.blueprint import legend_placement, panels
from twin.recording.compare import run_label, run_summary, write_comparison
from twin.recording.display import display_recipe, summary_rows
from twin.recording.replay import load_recording
from twin.recording.rig_geometry import arrow_length, rig_camera, rig_geometry


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_ten_volts_draw_an_arrow_longer_than_the_rotor_on_every_preset(name):
    geom = rig_geometry(build_model(load_params(name)))
    assert len(geom.arrows) == 2
    for arrow in geom.arrows:
        assert arrow_length(np.array([10.0]), arrow.radius)[0] >= 1.9 * arrow.radius
        v = np.linspace(-200, 200, 401)
        length = arrow_length(v, arrow.radius)
        assert np.all(np.diff(length) > 0) and np.allclose(length, -length[::-1])
        assert np.max(np.abs(length)) < 4 * arrow.radius  # the paper's 140 V stay in view
        assert arrow_length(np.array([np.nan, np.inf]), arrow.radius).tolist() == [0.0, 0.0]
    # the two thrust directions differ: lift (front) and a sideways push (back)
    dirs = {a.channel: a.direction for a in geom.arrows}
    assert abs(float(dirs[0] @ dirs[1])) < 1e-9


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_default_camera_is_oblique_on_the_pitch_hinge(name):
    geom = rig_geometry(build_model(load_params(name)))
    cam = rig_camera(geom)
    view = np.subtract(cam.target, cam.eye)
    view /= np.linalg.norm(view)
    # not edge-on: the eye is off the arm's vertical plane (x-z) and off the horizontal
    assert abs(view[1]) > 0.4 and abs(view[0]) > 0.4 and abs(view[2]) > 0.3
    assert cam.target[2] == pytest.approx(0.4)  # the yaw frame's height in the MJCF
    assert np.linalg.norm(np.subtract(cam.eye, cam.target)) > 0.5


def test_legend_goes_to_a_free_corner_or_gets_room_above_the_data():
    t = np.linspace(0.0, 1.0, 1000)
    rising = t[:, None]  # data fills the bottom left and the top right
    assert legend_placement(rising, entries=2).corner == rrb.Corner2D.LeftTop
    band = np.stack([np.full_like(t, 1.0), np.full_like(t, -1.0)], axis=1)  # +-1 everywhere
    placed = legend_placement(band, entries=2, fixed_range=(-1.15, 1.15))
    assert placed.corner == rrb.Corner2D.RightTop
    lo, hi = placed.y_range
    assert lo == -1.15 and hi > 1.15
    # the legend box (its height) now lies above the +1 line
    h = 2 * 0.105 + 0.07
    assert hi - h * (hi - lo) > 1.0


def test_normalised_error_is_left_out_without_a_finite_k_a():
    layout = {"/error/pitch": ("z1", "upper", "lower"), "/error/yaw": ("z1", "upper", "lower")}
    keys = {name for series in display_recipe(layout, [0.1, 0.1]).values() for *_, name in series}
    assert {"z1_deg", "z1_ka", "ka_upper", "ka_lower"} <= keys
    keys = {name for series in display_recipe(layout, [np.inf, np.inf]).values()
            for *_, name in series}
    assert keys == {"z1_deg"}


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("runs")
    a, b = d / "annibocc.rrd", d / "smc.rrd"
    assert heli2dof(["simulate", "--duration", "0.4", "--rrd", str(a), "--quiet"]) == 0
    assert heli2dof(["simulate", "--controller", "smc", "--duration", "0.4", "--rrd", str(b),
                     "--quiet"]) == 0
    return a, b


def test_comparison_overlays_the_runs_and_lists_their_results(two_runs, tmp_path):
    a, b = two_runs
    out = write_comparison([a, b], tmp_path / "cmp.rrd")
    ra, rb = load_recording(a), load_recording(b)
    assert run_label(ra) == "ANNIBOCC · paper" and run_label(rb) == "SMC · paper"
    values, names, text = {}, {}, ""
    reader = rrc.RrdReader(out)
    for chunk in reader.stream().to_chunks():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            values[chunk.entity_path] = np.array(batch.column("Scalars:scalars").to_pylist())
        if "SeriesLines:names" in batch.schema.names:
            names[chunk.entity_path] = batch.column("SeriesLines:names").to_pylist()[-1]
        if "TextDocument:text" in batch.schema.names:
            text = batch.column("TextDocument:text").to_pylist()[-1][0]
    deg = 180.0 / np.pi
    np.testing.assert_array_equal(values["/compare/1/tracking/yaw"][:, 0],
                                  rb.signal("/tracking/yaw:measured") * deg)
    np.testing.assert_array_equal(values["/compare/0/input/pitch"][:, 0],
                                  ra.signal("/input/pitch:tau"))
    assert names["/compare/0/error/pitch"] == ["1: ANNIBOCC · paper"]
    assert names["/compare/1/error/pitch"] == ["2: SMC · paper"]
    for rec in (ra, rb):  # the stored summaries, side by side
        assert rec.outcome["summary"] == run_summary(rec)
        rms = summary_rows(run_summary(rec))[1]
        assert f"{rms[1]} / {rms[2]}" in text.splitlines()[
            next(k for k, line in enumerate(text.splitlines()) if "RMS error" in line)]
    (bp,) = reader.blueprints()
    queries = set()
    for chunk in reader.stream(store=bp).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewContents:query" in batch.schema.names:
            queries.update(q for row in batch.column("ViewContents:query").to_pylist()
                           for q in row)
    for leaf in ("tracking/pitch", "error/yaw", "error_ka/pitch", "input/yaw"):
        assert any(f"/compare/0/{leaf}" in q for q in queries), leaf
        assert any(f"/compare/1/{leaf}" in q for q in queries), leaf


def test_summary_is_recomputed_from_the_signals_when_not_stored(two_runs):
    rec = load_recording(two_runs[0])
    stored = rec.outcome.pop("summary")
    again = run_summary(rec)
    for key in ("rms_error_rad", "max_abs_error_rad", "max_abs_u_d", "input_total_variation",
                "constraint_breaches", "steps"):
        np.testing.assert_allclose(again[key], stored[key], rtol=1e-12, err_msg=key)


def test_replay_compare_needs_two_runs_and_names_the_mistake(two_runs, capsys):
    a, b = two_runs
    assert heli2dof(["replay", str(a), "--compare"]) == 2
    assert "--compare needs two or more recordings, got 1" in capsys.readouterr().err
    assert heli2dof(["replay", str(a), str(b)]) == 2
    assert "add --compare" in capsys.readouterr().err
    assert heli2dof(["replay", str(a), str(b), "--compare", "--export", "x.csv"]) == 2
    assert "one recording at a time" in capsys.readouterr().err
    assert heli2dof(["replay", str(a), str(a.with_name("missing.rrd")), "--compare"]) == 2
    assert "missing.rrd" in capsys.readouterr().err


def test_internals_are_the_si_diagnostics_shown_by_family():
    """No copies of the internals: each family's tab shows the SI entities and hides the
    other families' series (a visible_series override); the error panels share one entity."""
    diag = ("z1", "z2", "alpha", "z1_over_ka")
    layout = {"/controller": ("w_norm", "V", "V_w"), "/controller/pitch": diag,
              "/controller/yaw": diag}
    internals = {p.name: p for p in panels(layout)["internals"]}
    assert set(internals) == {"errors", "barrier", "adaptive"}
    assert internals["errors"].visible == (("/controller/pitch", (False, True, True, False)),
                                           ("/controller/yaw", (False, True, True, False)))
    assert internals["barrier"].visible == (("/controller", (False, True, False)),
                                            ("/controller/pitch", (False, False, False, True)),
                                            ("/controller/yaw", (False, False, False, True)))
    assert internals["adaptive"].contents == ("/controller",)
    errors = [p for p in panels(layout)["grid"] if "error z1" in p.name]
    # the layout names no angle entity: their default keys as the rows hold them, in the
    # axis's display entity (schema.DISPLAY_HOSTS); the panel shows z1 in degrees and nothing else
    from twin.recording.blueprint import _default_layout

    keys = _default_layout()
    for p, ax in zip(errors, ("pitch", "yaw"), strict=True):
        ((entity, mask),) = p.visible
        assert entity == "/display" and p.contents == (entity,)
        assert [k for k, shown in zip(keys[entity], mask, strict=True) if shown] == \
            [f"/error/{ax}:z1_deg"]
