"""Viewer presentation of a heli2dof recording: the default blueprint and the series styles.

The blueprint is laid out for a 1600 x 1000 browser window (checked in headless Chromium by
``tests/test_viewer_browser.py``): on the left the 3D rig seen at an angle and, below it, tabs
opening on the **results** (the summary table, the stop, the parameters), then the
controller internals by family (one tab per group of like-scaled signals); on the right a
2 x 4 grid, pitch on the left and yaw on the right: tracking with y_d +- k_a, the tracking
error in the display unit, z1/k_a of both axes on +-1 beside tabs of rates, flags and
timing, and u_d, u_sent and tau. Every angle plot draws the display series of
:mod:`twin.recording.display` (angles in degrees, carried in the SI entities' rows), the
inputs, flags, timing and the controller internals the SI series; a panel that shows some
series of an entity hides the others with a ``visible_series`` override
(:attr:`Panel.visible`).
Inputs and internals aggregate samples per pixel by min/max, so that chattering and peaks
survive any zoom.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.archetypes import VisualizerInstruction
from rerun.blueprint.visualizers import VisualizableArchetype, Visualizer

from twin.recording.display import (
    ANGLE_UNIT,
    DEG_SUFFIX,
    FAMILIES,
    OTHER,
    display_recipe,
    internal_masks,
    logged_layout,
)
from twin.recording.rig_geometry import RIG_ROOT, RigCamera
from twin.recording.schema import (
    AXES,
    CONTROLLER,
    DISPLAY_HOSTS,
    HOSTED,
    META_TEXT,
    TIME,
    Layout,
    split_key,
)

__all__ = ["default_blueprint", "series_style", "style_batch", "SeriesStyle", "Panel",
           "panels", "MIN_MAX", "legend_placement", "Placement", "COLUMN_SHARES",
           "LEFT_ROW_SHARES", "GRID_COLUMNS", "GRID_ROWS"]

RGB = tuple[int, int, int]
_RED, _BLUE, _ORANGE, _GREY = (214, 39, 40), (31, 119, 180), (255, 127, 14), (90, 90, 90)
_PURPLE, _GREEN, _LIGHT_ORANGE = (118, 42, 131), (44, 160, 44), (253, 174, 97)
_DARK = (30, 30, 30)
#: Aggregation of samples that share a pixel: min and max, so peaks and chattering show.
MIN_MAX = "minmax"
#: The layout's shares: left column (rig over the run tabs) : right grid, and the rig : tabs
#: rows of the left column; the right grid has GRID_COLUMNS columns of GRID_ROWS rows.
COLUMN_SHARES = (9.0, 11.0)
LEFT_ROW_SHARES = (1.0, 1.0)
GRID_COLUMNS, GRID_ROWS = 2, 4


@dataclass(frozen=True)
class SeriesStyle:
    """Legend name, colour (None: the viewer's), line width (px) of one series."""

    name: str
    colour: RGB | None = None
    width: float | None = None


# per-family styles of the fixed entities, by series key
# measured wide under a thin y_d: both show although they differ by a fraction of a degree
_TRACKING = {"true": SeriesStyle("true", _BLUE, 1.5),
             "measured": SeriesStyle("measured", _ORANGE, 3.0),
             "y_d": SeriesStyle("y_d", _DARK, 1.0),
             "upper": SeriesStyle("y_d ± k_a", _RED), "lower": SeriesStyle("y_d ± k_a", _RED)}
_STYLES: dict[str, dict[str, SeriesStyle]] = {
    "/tracking": _TRACKING,
    "/rate": {"true": SeriesStyle("true", _BLUE, 1.5),
              "measured": SeriesStyle("measured", _ORANGE, 3.0),
              "y_d": SeriesStyle("y_d rate", _DARK, 1.0)},
    "/error": {"z1": SeriesStyle("z1", _BLUE), "upper": SeriesStyle("±k_a", _RED),
               "lower": SeriesStyle("±k_a", _RED)},
    # u_d wide and light under a thin u_sent: both show where they coincide (the twin)
    "/input": {"u_d": SeriesStyle("u_d", _LIGHT_ORANGE, 4.0),
               "u_sent": SeriesStyle("u_sent", _PURPLE, 1.0),
               "tau": SeriesStyle("tau", _GREEN, 1.5)},
}
# The angle plots draw the display series (degrees, display.DEG_SUFFIX), styled as the SI
# series they scale; the SI series of those entities, hidden there, share one legend name
# per unit. The viewer groups legend entries by name and a group takes one visibility: an
# SI series named like its display copy would hide the copy too.
#: Legend name of the (hidden) SI series of the angle entities, by family.
SI_NAMES = {"/tracking": "SI values [rad]", "/rate": "SI values [rad/s]",
            "/error": "SI values [rad]"}
for _fam, _family_styles in (("/tracking", _TRACKING), ("/rate", _STYLES["/rate"]),
                             ("/error", _STYLES["/error"])):
    _family_styles.update({k + DEG_SUFFIX: v for k, v in list(_family_styles.items())})
    _family_styles.update({k: SeriesStyle(SI_NAMES[_fam], v.colour, v.width)
                           for k, v in list(_family_styles.items()) if not k.endswith(DEG_SUFFIX)})
_STYLES["/error"].update({"ka_upper": SeriesStyle("±1 = k_a", _RED),
                          "ka_lower": SeriesStyle("±1 = k_a", _RED)})
#: z1 / k_a of each axis (``/error/<ax>:z1_ka``), both axes in one panel.
_Z1_KA = {"pitch": SeriesStyle("pitch z1/k_a", _BLUE), "yaw": SeriesStyle("yaw z1/k_a", _ORANGE)}
#: Entity families whose samples are aggregated by min/max (inputs and internals).
_MIN_MAX_FAMILIES = ("/input", CONTROLLER, "/error", "/flags", "/timing")


def _family(entity: str) -> str:
    return entity.rsplit("/", 1)[0] if entity.count("/") > 1 else entity


def series_style(entity: str, keys: Sequence[str]) -> tuple[list[SeriesStyle], str | None]:
    """Styles of a file entity's series (a hosted SI entity's as that entity styles them,
    :data:`~twin.recording.schema.HOSTED`) and its aggregation policy (None: the viewer's;
    a host of entities of both policies has none: its panels override it)."""
    styles, policy = _series_style(entity, tuple(keys))
    return list(styles), policy


@functools.lru_cache(maxsize=256)
def _series_style(entity: str, keys: tuple[str, ...]
                  ) -> tuple[tuple[SeriesStyle, ...], str | None]:
    """:func:`series_style`, memoised (a pure function of its arguments): a blueprint asks
    it for the same host's 40-odd series in every panel that shows a part of it."""
    parts: dict[str, list[tuple[int, str]]] = {}
    for j, key in enumerate(keys):
        source, leaf = split_key(entity, key)
        parts.setdefault(source, []).append((j, leaf))
    styles: list[SeriesStyle] = [SeriesStyle("")] * len(keys)
    policies = set()
    for source, items in parts.items():
        own, policy = _own_style(source, [leaf for _, leaf in items])
        policies.add(policy)
        for (j, _), style in zip(items, own, strict=True):
            styles[j] = style
    return tuple(styles), (policies.pop() if len(policies) == 1 else None)


def aggregation(entity: str) -> str | None:
    """Aggregation policy of an SI entity's samples (None: the viewer's)."""
    return MIN_MAX if any(entity == f or entity.startswith(f + "/")
                          for f in _MIN_MAX_FAMILIES) else None


def _own_style(entity: str, keys: Sequence[str]) -> tuple[list[SeriesStyle], str | None]:
    """Styles of an SI entity's series and its aggregation policy (None: the viewer's)."""
    family = _family(entity)
    policy = aggregation(entity)
    style = _STYLES.get(entity, _STYLES.get(family))
    if family == "/error" and style is not None:
        style = {**style, "z1_ka": _Z1_KA.get(entity.rsplit("/", 1)[1], SeriesStyle("z1/k_a"))}
    if style is not None and all(k in style for k in keys):
        return [style[k] for k in keys], policy
    if entity in (f"{CONTROLLER}/{ax}" for ax in AXES):
        return [SeriesStyle(f"{k} {entity.rsplit('/', 1)[1]}") for k in keys], policy
    if entity.startswith(CONTROLLER + "/"):
        name = entity[len(CONTROLLER) + 1:]
        return [SeriesStyle(f"{name}[{k}]") for k in keys], policy
    if entity == "/reference/accel":
        return [SeriesStyle(f"y_d accel {k}") for k in keys], policy
    return [SeriesStyle(k) for k in keys], policy


def _static_field(path: str, component: str, component_type: str,
                  arrow_type: pa.DataType) -> pa.Field:
    meta = {b"rerun:kind": b"data", b"rerun:archetype": b"rerun.archetypes.SeriesLines",
            b"rerun:component": component.encode(),
            b"rerun:component_type": component_type.encode(),
            b"rerun:entity_path": path.encode()}
    return pa.field(f"{path}:{component}", arrow_type, metadata=meta)


def style_batch(layout: Layout) -> pa.RecordBatch:
    """One static row of ``SeriesLines`` names, colours, widths and aggregation policy for
    every entity of ``layout`` (what ``rec.log(path, rr.SeriesLines(...), static=True)``
    per entity gives, in one batch; send it with ``index=None``)."""
    fields, arrays = [], []
    for entity, keys in layout.items():
        styles, policy = series_style(entity, keys)
        colours = [s.colour for s in styles]
        widths = [s.width for s in styles]
        lines = rr.SeriesLines(
            names=[s.name for s in styles],
            colors=None if any(c is None for c in colours) else colours,
            widths=None if all(w is None for w in widths) else [w or 1.0 for w in widths],
            aggregation_policy=policy)
        for batch in lines.as_component_batches():
            descr = batch.component_descriptor()
            values = batch.as_arrow_array()
            fields.append(_static_field(entity, descr.component, descr.component_type,
                                        pa.list_(values.type)))
            arrays.append(pa.ListArray.from_arrays(pa.array([0, len(values)], pa.int32()),
                                                   values))
    return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))


@dataclass(frozen=True)
class Panel:
    """A time-series panel of the default blueprint.

    Attributes
    ----------
    name
        Title.
    contents
        Entity paths.
    visible
        (entity, mask) pairs: of these entities the panel shows only the series whose mask
        entry is true (a ``visible_series`` override; the others are named
        :data:`HIDDEN`, one hollow legend entry); the others it shows whole.
    policy
        Aggregation policy of its series (None: their entity's).
    """

    name: str
    contents: tuple[str, ...]
    visible: tuple[tuple[str, tuple[bool, ...]], ...] = ()
    policy: str | None = None


#: Legend name of the series a panel hides (the viewer lists them, hollow, under one name).
HIDDEN = "other series"


def panels(layout: Layout | None = None) -> dict[str, list[Panel]]:
    """The time-series panels of :func:`default_blueprint`, by place (``grid``, ``inputs``,
    ``internals``: the lower-left tabs after the results, ``lower_left``: the tabs beside
    z1/k_a), for the entities of ``layout`` (None: the full set)."""
    u = ANGLE_UNIT
    full = {**_default_layout(), **(layout or {})}   # entities it lacks: the defaults

    def part(entity: str, keep=lambda key: True) -> tuple[str, tuple[bool, ...]]:
        """(file entity, mask): the series of SI ``entity`` that ``keep`` keeps, in the
        rows of the entity that holds them (its host, or itself)."""
        host = entity if entity in full else HOSTED.get(entity, entity)
        found = None
        for where in (host, DISPLAY_HOSTS.get(host)):   # /4: the display series apart
            if where is None:
                continue
            mask = tuple(src == entity and bool(keep(leaf)) for src, leaf in
                         (split_key(where, k) for k in full.get(where, ())))
            if any(mask):
                return where, mask
            found = found or (where, mask)
        return found

    def panel(name: str, *parts: tuple[str, tuple[bool, ...]], of: str) -> Panel:
        masks: dict[str, tuple[bool, ...]] = {}
        for entity, mask in parts:   # parts in one host's rows: one override shows them all
            old = masks.get(entity, (False,) * len(mask))
            masks[entity] = tuple(a or b for a, b in zip(old, mask, strict=True))
        return Panel(name, tuple(masks), tuple(masks.items()), aggregation(of))

    def degrees(key: str) -> bool:
        return key.endswith(DEG_SUFFIX)

    # the angle plots show the display series (degrees) of the SI entities, nothing else
    grid = [panel(f"{ax} tracking [{u}]", part(f"/tracking/{ax}", degrees),
                  of="/tracking") for ax in AXES]
    grid += [panel(f"{ax} error z1 = measured − y_d [{u}]",
                   part(f"/error/{ax}", lambda k: k == "z1" + DEG_SUFFIX), of="/error")
             for ax in AXES]
    normalised = ("z1_ka", "ka_upper", "ka_lower")
    grid.append(panel("z1 / k_a, both axes [1]: ±1 is the constraint",
                      *(part(f"/error/{ax}", lambda k: k in normalised) for ax in AXES),
                      of="/error"))
    inputs = [panel(f"{ax} input: u_d, u_sent, tau [V]", part(f"/input/{ax}"), of="/input")
              for ax in AXES]
    if layout is None:
        internals = [Panel("internals", (CONTROLLER, f"{CONTROLLER}/**"))]
    else:
        internals = _internals(layout, part)
    lower = [panel(f"rates [{u}/s]", *(part(f"/rate/{ax}", degrees) for ax in AXES),
                   of="/rate"),
             panel("flags [0/1]", part("/flags"), of="/flags"),
             panel("timing [s]", part("/timing"), of="/timing")]
    return {"grid": grid, "inputs": inputs, "internals": internals, "lower_left": lower}


def _internals(layout: Layout, part: Callable[..., tuple[str, tuple[bool, ...]]]
               ) -> list[Panel]:
    """The controller internals' panels, one per family, for the file entities of
    ``layout``: each family's series of the SI entities ``/controller`` and
    ``/controller/<ax>`` (:func:`~twin.recording.display.internal_masks`) in the rows that
    hold them (``part``: their own, or their host's, aggregated by min/max)."""
    si: dict[str, list[str]] = {}
    for where, keys in layout.items():
        for key in keys:
            source, leaf = split_key(where, key)
            if source == CONTROLLER or source.startswith(CONTROLLER + "/"):
                si.setdefault(source, []).append(leaf)
    out = []
    for key, masks in internal_masks({e: tuple(k) for e, k in si.items()}).items():
        merged: dict[str, tuple[bool, ...]] = {}
        for entity, mask in masks.items():
            shown = {leaf for leaf, keep in zip(si[entity], mask, strict=True) if keep}
            where, host_mask = part(entity, lambda leaf, shown=shown: leaf in shown)
            old = merged.get(where, (False,) * len(host_mask))
            merged[where] = tuple(a or b for a, b in zip(old, host_mask, strict=True))
        hosted = any(where not in si for where in merged)
        out.append(Panel(key, tuple(merged), tuple(merged.items()),
                         aggregation(CONTROLLER) if hosted else None))
    return out


def _default_layout() -> Layout:
    """The fixed entities' series as their rows hold them (the stored SI series, then the
    display series) on a rig that knows its true state (the panels' masks when no layout
    is given; the flags are not known before a run)."""
    from twin.recording.schema import (
        ERROR_SERIES,
        INPUT_SERIES,
        LOOP_SERIES,
        RATE_SERIES,
        TIMING_SERIES,
        TRACKING_SERIES,
    )

    si = {**{f"/tracking/{ax}": TRACKING_SERIES for ax in AXES},
          **{f"/rate/{ax}": RATE_SERIES for ax in AXES},
          **{f"/error/{ax}": ERROR_SERIES for ax in AXES},
          **{f"/input/{ax}": INPUT_SERIES for ax in AXES},
          "/reference/accel": AXES, "/timing": TIMING_SERIES, "/loop": LOOP_SERIES}
    return logged_layout(si, display_recipe(si, [0.1, 0.1]))


def _family_title(key: str) -> str:
    for family in FAMILIES:
        if family.key == key:
            return family.title
    return "other diagnostics [SI]" if key == OTHER.key else "controller internals [SI]"


#: Size of a legend, as fractions of a grid cell's plot area (about 400 x 180 px at
#: 1600 x 1000): its width, and its height per entry plus the frame.
LEGEND_WIDTH = 0.3
LEGEND_ENTRY, LEGEND_FRAME = 0.105, 0.07
#: Most of a plot's height given up to make room for a legend above the data.
MAX_HEADROOM = 0.45
_CORNERS = (rrb.Corner2D.RightTop, rrb.Corner2D.LeftTop, rrb.Corner2D.RightBottom,
            rrb.Corner2D.LeftBottom)


@dataclass(frozen=True)
class Placement:
    """Where a panel's legend goes, and the y range that makes room for it (None: auto)."""

    corner: rrb.Corner2D
    y_range: tuple[float, float] | None = None


def legend_placement(values: np.ndarray, entries: int,
                     fixed_range: tuple[float, float] | None = None) -> Placement:
    """A legend corner that covers no data of ``values``, or a y range that makes one.

    Parameters
    ----------
    values
        (N, S) samples of the panel's series over its time axis (NaN ignored).
    entries
        Legend entries (series with equal names share one).
    fixed_range
        The panel's y range when it is fixed; default: the viewer's auto range (data
        range plus 5 %).

    The legend box is :data:`LEGEND_WIDTH` of the time axis wide and
    ``entries * LEGEND_ENTRY + LEGEND_FRAME`` of the height tall. The first corner of
    right-top, left-top, right-bottom, left-bottom with no sample inside the box is
    chosen; if none is free, the top of the y range is raised until the right-top box
    clears the data (at most :data:`MAX_HEADROOM` of the height), else the corner with
    the fewest samples under it is taken.
    """
    y = np.asarray(values, dtype=float).reshape(len(values), -1)
    finite = y[np.isfinite(y)]
    if finite.size == 0:
        return Placement(rrb.Corner2D.RightTop)
    if fixed_range is None:
        lo, hi = float(finite.min()), float(finite.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
        lo, hi = lo - pad, hi + pad
    else:
        lo, hi = fixed_range
    h = min(0.95, entries * LEGEND_ENTRY + LEGEND_FRAME)
    n = len(y)
    k = max(1, int(np.ceil(LEGEND_WIDTH * n)))
    windows = {"Left": y[:k], "Right": y[n - k:]}

    def covered(corner: rrb.Corner2D, top: float) -> int:
        side = "Left" if corner.name.startswith("Left") else "Right"
        w = windows[side]
        band = ((top - h * (top - lo), top) if corner.name.endswith("Top")
                else (lo, lo + h * (top - lo)))
        return int(np.count_nonzero((w >= band[0]) & (w <= band[1])))

    for corner in _CORNERS:
        if covered(corner, hi) == 0:
            return Placement(corner, None if fixed_range is None else (lo, hi))
    peak = float(np.nanmax(windows["Right"]))
    if np.isfinite(peak) and h < MAX_HEADROOM + 0.5:
        top = (peak - h * lo) / (1.0 - h) + 0.02 * (hi - lo)
        if (top - hi) / (top - lo) <= MAX_HEADROOM:
            return Placement(rrb.Corner2D.RightTop, (lo, max(top, hi)))
    best = min(_CORNERS, key=lambda c: covered(c, hi))
    return Placement(best, None if fixed_range is None else (lo, hi))


def _matches(entity: str, found: str) -> bool:
    return found == entity or (entity.endswith("/**") and found.startswith(entity[:-3]))


def _legend_entries(layout: Layout | None, panel: Panel) -> int:
    """Entries of a panel's legend: the viewer lists the hidden series too (hollow, all
    under :data:`HIDDEN` where the panel names them)."""
    names: set[str] = set()
    masks = dict(panel.visible)
    for entity in panel.contents:
        for found, keys in (layout or {}).items():
            if _matches(entity, found):
                names.update(_names(found, keys, masks.get(found)))
    return max(1, len(names))


def _names(entity: str, keys: Sequence[str], mask: Sequence[bool] | None) -> list[str]:
    """A panel's legend names of an entity's series: their own, the hidden ones
    :data:`HIDDEN` (where the panel has a mask of this entity's length)."""
    own = [st.name for st in series_style(entity, keys)[0]]
    if mask is None or len(mask) != len(own):
        return own
    return [name if shown else HIDDEN for name, shown in zip(own, mask, strict=True)]


def _panel_values(data: Mapping[str, np.ndarray], panel: Panel) -> np.ndarray | None:
    cols = []
    masks = dict(panel.visible)
    for entity in panel.contents:
        for found, block in data.items():
            if _matches(entity, found):
                values = np.asarray(block, dtype=float).reshape(len(block), -1)
                if found in masks and len(masks[found]) == values.shape[1]:
                    values = values[:, np.asarray(masks[found], dtype=bool)]
                cols.append(values)
    return np.concatenate(cols, axis=1) if cols else None


class _TimeSeriesView(rrb.TimeSeriesView):
    """A time-series view whose overrides cost one blueprint chunk each, not two.

    rerun 0.41 logs a visualizer's instruction and its component overrides as two rows on
    the same blueprint path, and every row of a blueprint is a chunk of its own; sending and
    closing cost about 0.6 M instructions a chunk (callgrind, ``docs/recording.md``). This
    logs both in one row: the same components on the same path, the viewer reads them the
    same (``tests/test_recording_rrd.py`` compares every path and component).
    ``_log_visualizer_like`` is rerun's own (pinned ``<0.42``); any other visualizer kind
    goes to it unchanged.
    """

    def _log_visualizer_like(self, stream: rr.RecordingStream, base_visualizer_path: str,
                             visualizer: object) -> object:
        if isinstance(visualizer, VisualizableArchetype):
            visualizer = visualizer.visualizer()
        if isinstance(visualizer, Visualizer) and visualizer.overrides:
            stream.log(f"{base_visualizer_path}/{visualizer.id}",
                       VisualizerInstruction(visualizer.visualizer_type,
                                             component_map=visualizer.mappings),
                       visualizer.overrides)
            return visualizer.id
        return super()._log_visualizer_like(stream, base_visualizer_path, visualizer)


def _view(panel: Panel, *, layout: Layout | None = None,
          data: Mapping[str, np.ndarray] | None = None, legend: bool = True,
          fixed_range: tuple[float, float] | None = None,
          default_corner: rrb.Corner2D = rrb.Corner2D.RightTop) -> rrb.TimeSeriesView:
    corner, y_range = default_corner, fixed_range
    values = None if data is None else _panel_values(data, panel)
    if legend and values is not None and len(values):
        placement = legend_placement(values, _legend_entries(layout, panel), fixed_range)
        corner, y_range = placement.corner, placement.y_range
    keys_of = layout or _default_layout()
    overrides = {}
    for entity, mask in panel.visible:
        names = _names(entity, keys_of.get(entity, ()), mask)
        overrides[entity] = rr.SeriesLines.from_fields(
            visible_series=list(mask), aggregation_policy=panel.policy,
            names=names if len(names) == len(mask) else None)
    return _TimeSeriesView(
        name=panel.name, origin="/", contents=list(panel.contents),
        overrides=overrides or None,
        plot_legend=rrb.PlotLegend(corner) if legend else rrb.PlotLegend(visible=False),
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range))


def default_blueprint(layout: Layout | None = None, camera: RigCamera | None = None,
                      data: Mapping[str, np.ndarray] | None = None) -> rrb.Blueprint:
    """The viewer layout of one run (see the module docstring).

    Parameters
    ----------
    layout
        SI and display entities of the recording (picks the internals' families; None:
        one panel for all internals).
    camera
        Default 3D eye (:func:`~twin.recording.rig_geometry.rig_camera`); None: the viewer's.
    data
        Entity -> (N, S) values of the whole run: legends are then placed where they
        cover no data (:func:`legend_placement`); None: top right.
    """
    p = panels(layout)
    grid = p["grid"]
    kw = {"layout": layout, "data": data}
    views: list[rrb.View | rrb.Container] = [_view(v, **kw) for v in grid[:2]]
    # one series: the title says it
    views += [_view(v, layout=layout, legend=False) for v in grid[2:4]]
    views.append(_view(grid[4], fixed_range=(-1.15, 1.15), **kw))
    internals = [_view(Panel(_family_title(v.name), v.contents, v.visible, v.policy), **kw)
                 for v in p["internals"]]
    views.append(rrb.Tabs(*[_view(v, **kw) for v in p["lower_left"]], active_tab=0,
                          name="rates, flags, timing"))
    views += [_view(v, **kw) for v in p["inputs"]]
    eye = None if camera is None else rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=camera.eye, look_target=camera.target,
        eye_up=camera.up)
    rig = rrb.Spatial3DView(name="rig (thrust arrows: red Vp, blue Vy)", origin=RIG_ROOT,
                            eye_controls=eye)
    results = rrb.TextDocumentView(name="results", origin=META_TEXT)
    lower = rrb.Tabs(results, *internals, active_tab=0, name="results and internals")
    assert len(views) == GRID_COLUMNS * GRID_ROWS  # no empty cell
    left = rrb.Vertical(rig, lower, row_shares=list(LEFT_ROW_SHARES))
    right = rrb.Grid(*views, grid_columns=GRID_COLUMNS)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=list(COLUMN_SHARES)),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline=TIME))
