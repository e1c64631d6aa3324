"""Viewer presentation of a heli2dof recording: the default blueprint, the series styles
(legend names and colours) and the markdown run description."""

from __future__ import annotations

import json
from typing import Any

import pyarrow as pa
import rerun.blueprint as rrb

from twin.recording.rig_geometry import RIG_ROOT
from twin.recording.schema import AXES, CONTROLLER, META_TEXT, TIME, Layout

__all__ = ["default_blueprint", "series_style", "style_batch", "description"]


# viewer styles: legend label and colour (RGB) of the series keys of the fixed entities
_RED, _BLUE, _ORANGE, _GREY = (214, 39, 40), (31, 119, 180), (255, 127, 14), (60, 60, 60)
_STYLES: dict[str, dict[str, tuple[str, tuple[int, int, int]]]] = {
    "/tracking": {"true": ("true", _BLUE), "measured": ("measured", _ORANGE),
                  "y_d": ("y_d", _GREY), "upper": ("y_d + k_a", _RED),
                  "lower": ("y_d - k_a", _RED)},
    "/rate": {"true": ("true", _BLUE), "measured": ("measured", _ORANGE),
              "y_d": ("y_d rate", _GREY)},
    "/error": {"z1": ("z1", _BLUE), "upper": ("+k_a", _RED), "lower": ("-k_a", _RED)},
    "/input": {"u_d": ("u_d", _ORANGE), "u_sent": ("u_sent", (148, 103, 189)),
               "tau": ("tau", (44, 160, 44))},
}


def series_style(entity: str, keys: tuple[str, ...]) -> tuple[list[str], list[tuple] | None]:
    """Legend names and colours (RGB, or None: the viewer's) of an entity's series."""
    family = entity.rsplit("/", 1)[0] if entity.count("/") > 1 else entity
    style = _STYLES.get(family)
    if style is not None and all(k in style for k in keys):
        return [style[k][0] for k in keys], [style[k][1] for k in keys]
    if entity in (f"{CONTROLLER}/{ax}" for ax in AXES):
        return [f"{k} {entity.rsplit('/', 1)[1]}" for k in keys], None
    if entity.startswith(CONTROLLER + "/"):
        name = entity[len(CONTROLLER) + 1:]
        return [f"{name}[{k}]" for k in keys], None
    if entity == "/reference/accel":
        return [f"y_d accel {k}" for k in keys], None
    return list(keys), None


def _static_field(path: str, archetype: str, component: str, component_type: str,
                  arrow_type: pa.DataType) -> pa.Field:
    meta = {b"rerun:kind": b"data", b"rerun:archetype": archetype.encode(),
            b"rerun:component": component.encode(),
            b"rerun:component_type": component_type.encode(),
            b"rerun:entity_path": path.encode()}
    return pa.field(f"{path}:{component}", arrow_type, metadata=meta)


def style_batch(layout: Layout) -> pa.RecordBatch:
    """One static row of ``SeriesLines`` names (and colours) for every entity of ``layout``
    (what ``rec.log(path, rr.SeriesLines(...), static=True)`` per entity gives; send it
    with ``index=None``)."""
    fields, arrays = [], []
    archetype = "rerun.archetypes.SeriesLines"
    for entity, keys in layout.items():
        names, colours = series_style(entity, keys)
        fields.append(_static_field(entity, archetype, "SeriesLines:names",
                                    "rerun.components.Name", pa.list_(pa.string())))
        arrays.append(pa.array([names], type=pa.list_(pa.string())))
        if colours is not None:
            packed = [(r << 24) | (g << 16) | (b << 8) | 0xFF for r, g, b in colours]
            fields.append(_static_field(entity, archetype, "SeriesLines:colors",
                                        "rerun.components.Color", pa.list_(pa.uint32())))
            arrays.append(pa.array([packed], type=pa.list_(pa.uint32())))
    return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))


def default_blueprint() -> rrb.Blueprint:
    """Viewer layout: 3D rig, tracking with bounds, errors with +-k_a, u_d vs tau,
    controller internals and timing (one entity per plot, see :func:`entity_layout`)."""

    def series(name: str, *contents: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin="/", contents=list(contents))

    tracking = [series(f"{ax} tracking [rad]", f"/tracking/{ax}") for ax in AXES]
    errors = [series(f"{ax} error z1 with ±k_a [rad]", f"/error/{ax}") for ax in AXES]
    inputs = [series(f"{ax} u_d vs tau [V]", f"/input/{ax}") for ax in AXES]
    internals = rrb.Tabs(
        *[series(f"{ax} controller internals", f"{CONTROLLER}/{ax}") for ax in AXES],
        series("controller scalars", CONTROLLER),
        series("all controller internals", f"{CONTROLLER}/**"),
        series("flags", "/flags"),
        series("rates [rad/s]", "/rate/**"),
        name="controller")
    timing = series("timing [s]", "/timing")
    left = rrb.Vertical(
        rrb.Spatial3DView(name="rig", origin=RIG_ROOT),
        rrb.Tabs(timing, rrb.TextDocumentView(name="run", origin=META_TEXT)),
        row_shares=[3, 2])
    right = rrb.Grid(*tracking, *errors, *inputs, internals, grid_columns=2)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIME), collapse_panels=False)


def description(meta: dict[str, Any]) -> str:
    """A markdown summary of the metadata for the viewer."""
    lines = ["# heli2dof run", ""]
    for key in ("controller", "reference", "duration_s", "control_period_s", "rig", "backlash",
                "seed", "k_a", "version", "git_commit"):
        if key in meta:
            lines.append(f"- **{key}**: `{json.dumps(meta[key])}`")
    for key in ("plant", "nominal"):
        if isinstance(meta.get(key), dict):
            lines.append(f"- **{key}**: `{meta[key].get('name', '?')}`")
    lines += ["", "Full metadata (JSON) is stored under `/meta/run`; settings:", "", "```json",
              json.dumps(meta.get("controller_settings"), indent=1), "```"]
    return "\n".join(lines)


