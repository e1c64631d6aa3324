"""rerun recorder of a closed-loop run: every signal, a 3D rig and a default blueprint.

:class:`Recorder` is a :class:`~twin.run.loop.StepSink`. The control loop only tells it how
many rows of the preallocated :class:`~twin.run.runlog.RunLog` are final (an integer store
per step); a background thread turns finished rows into Arrow columns (numpy slices, no
Python work per row) and sends them with one ``RecordingStream.send_record_batch`` per
flush, so that no per-step ``rr.log`` runs on the control thread (design.md section 8:
``rr.log`` costs about 32 us a call).

Layout ``heli2dof.recording/2``: the signals are grouped into few **multi-series
entities** (one ``rr.Scalars`` row of S float64 values per step, S series), one entity
per viewer plot, e.g. ``/tracking/pitch`` = [true, measured, y_d, upper, lower]. Every
entity is on two timelines, ``time`` (run time, a duration) and ``step`` (control-step
index). The series keys of every entity are stored as JSON under ``/meta/layout``; a
signal is named ``<entity path>:<series key>`` (``/input/pitch:tau``), which is also its
export column. The table is :data:`LAYOUT_DOC` and ``docs/recording.md``. Static metadata
(plant and nominal parameters, controller and gains, reference, seed, version, git
commit, k_a, backlash, rig URI) is stored as JSON under ``/meta/run``.

Nothing is lost on a stop: :meth:`Recorder.finish` runs on every stop path of
:func:`~twin.run.loop.run_closed_loop` (breach, exception, Ctrl-C, and SIGTERM/SIGHUP, which
the CLI turns into Ctrl-C); it sends the remaining rows, writes ``/meta/outcome`` and closes
the file, which ``rerun rrd verify`` then accepts. Little is lost on a kill: every
``flush_interval_s`` the sender pushes what it sent down to the file, so a SIGKILL, an OOM
kill or a power cut loses about the last interval (the file then has no footer; replay
reads it with a warning and ``heli2dof replay RUN.rrd --repair`` finishes it). A run that
fails before its first step (the rig never answered) is closed by :meth:`Recorder.abandon`
with its metadata and stop record.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import pyarrow as pa
import rerun as rr

from twin.errors import RecordingError
from twin.recording.blueprint import default_blueprint, style_batch
from twin.recording.display import (
    Recipe,
    display_keys,
    display_recipe,
    fill_display,
    logged_display,
    logged_layout,
    recipe_widths,
    summary_markdown,
    with_display,
)
from twin.recording.rig_geometry import (
    RigComponent,
    RigGeometry,
    log_rig_static,
    rig_blocks,
    rig_camera,
    rig_geometry,
    rig_width,
)
from twin.recording.schema import (
    APP_ID,
    AXES,
    CONTROLLER,
    DERIVED,
    ERROR_SERIES,
    INPUT_SERIES,
    LOOP_SERIES,
    META_LAYOUT,
    META_OUTCOME,
    META_RUN,
    META_TEXT,
    RATE_SERIES,
    ROTOR_SERIES,
    SCHEMA,
    STATE_NAMES,
    STEP,
    TIME,
    TIMING_SERIES,
    TRACKING_SERIES,
    Layout,
    column_name,
    grown_layout,
    split_key,
    stored_layout,
)
from twin.run.loop import summarize

if TYPE_CHECKING:
    from twin.plant.params import HeliParams
    from twin.run.loop import RunResult
    from twin.run.runlog import RunLog

__all__ = ["APP_ID", "SCHEMA", "TIME", "STEP", "AXES", "STATE_NAMES", "Recorder",
           "RecordingError", "recorder_for_cli", "default_blueprint", "signal_columns",
           "entity_layout", "entity_blocks", "column_name", "META_RUN", "META_OUTCOME",
           "META_LAYOUT", "scalar_batch", "style_batch", "layout_width", "Layout", "FOOTER_MAX_S",
           "stored_blocks", "logged_layout"]

log = logging.getLogger(__name__)

#: Largest chunk, rows, and the background flush period, s. The sender wakes every period,
#: sends whatever is final in one batch and flushes the stream to its file: a real-time
#: 1 kHz run gives chunks of about 250 rows (live view lags by about that much, a killed
#: run loses about that much), a faster-than-real-time sim larger ones (the 25 s paper run
#: about 12 000 rows a period: one chunk, not two of 8192 rows: 6 % fewer instructions of
#: the recorder, callgrind); each send has a fixed cost, so fewer, larger chunks are
#: cheaper; the cap bounds the reused send buffers (about 6 MB each at 16384 rows of 45
#: values) after a stall however long the run.
CHUNK_ROWS = 16384
FLUSH_INTERVAL_S = 0.25
#: Longest wait for one periodic flush to reach the file, s (a stalled disk must not
#: stall the sender for ever; the final flush in :meth:`Recorder.close` waits longer).
FLUSH_TIMEOUT_S = 5.0
#: The 3D rig is logged every this many steps (100 Hz at 1 kHz: far above what the
#: viewer shows, a tenth of the cost; the pose at the time cursor lags by < 10 ms).
RIG_EVERY = 10
#: The viewer's display series (the degree copies, :mod:`twin.recording.display`; not
#: signals: export and replay read none) are logged every this many steps, and at the last
#: step, in an entity of their own (``/display``, layout ``/4``): 100 Hz at 1 kHz, as
#: the 3D rig. They were a third of the values of every step, and the recorder's cost goes
#: by the bytes rerun compresses.
DISPLAY_EVERY = RIG_EVERY
#: Longest planned run whose file gets an RRD footer, s of run time. A footer is a manifest
#: of every chunk (one per entity per send: about 80 a second in real time), which the
#: writer holds in memory until the file closes: measured 6.7 MiB a minute in real time
#: (a 600 s run grew from 268 to 335 MiB), 0.3 kB a chunk in a synthetic test. A longer
#: run's file is written without one (still a valid RRD: replay reads it, and ``heli2dof
#: replay RUN.rrd --repair`` or ``rerun rrd optimize`` adds one).
FOOTER_MAX_S = 120.0
#: A stream no viewer watches gets its first blueprint with the first rows sent this long
#: after the start, wall s (a run killed later keeps a laid-out file); a run that ends
#: sooner (a simulation faster than real time: the 25 s paper run takes about a second)
#: gets only the final one, at the stop: a blueprint costs about 25 ms of CPU (113 rerun
#: log calls), a quarter of what recording such a run costs. A live viewer gets it at once.
FIRST_BLUEPRINT_S = 3.0
#: Reused send buffers kept per dtype (two chunks in flight are the most seen).
_POOL_BUFFERS = 3
#: What building and logging the 3D rig may raise (a parameter set the MJCF builder refuses,
#: an XML or geometry error from MuJoCo, a rerun logging error); the run goes on without it.
_RIG_ERRORS = (ValueError, TypeError, KeyError, IndexError, OSError, RuntimeError,
               mujoco.FatalError)


def _width(arr: np.ndarray) -> int:
    return int(np.prod(arr.shape[1:], dtype=int)) if arr.ndim > 1 else 1


def entity_layout(runlog: RunLog, *, with_true: bool = True) -> Layout:
    """The entities and their series keys for the signals ``runlog`` holds now.

    Parameters
    ----------
    runlog
        The run's buffers (diagnostics and flags appear on first use; the layout only
        grows, by appending, as they do).
    with_true
        Include the true state (``true`` series of ``/tracking`` and ``/rate``); a real
        rig never knows it.
    """
    keep = (lambda keys: keys) if with_true else (lambda keys: tuple(k for k in keys
                                                                    if k != "true"))
    out: Layout = {}
    for ax in AXES:
        out[f"/tracking/{ax}"] = keep(TRACKING_SERIES)
    for ax in AXES:
        out[f"/rate/{ax}"] = keep(RATE_SERIES)
    out["/reference/accel"] = AXES
    for ax in AXES:
        out[f"/error/{ax}"] = ERROR_SERIES
    for ax in AXES:
        out[f"/input/{ax}"] = INPUT_SERIES
    if runlog.rotor_speed_measured:
        for ax in AXES:
            out[f"/rotor/{ax}"] = ROTOR_SERIES
    diagnostics = dict(runlog.diagnostics)
    scalars = tuple(name for name, arr in diagnostics.items() if arr.ndim == 1)
    if scalars:
        out[CONTROLLER] = scalars
    pairs = tuple(name for name, arr in diagnostics.items() if arr.ndim > 1 and _width(arr) == 2)
    if pairs:  # [pitch, yaw] diagnostics: one entity per axis, a series per diagnostic
        for ax in AXES:
            out[f"{CONTROLLER}/{ax}"] = pairs
    for name, arr in diagnostics.items():
        if arr.ndim > 1 and _width(arr) != 2:
            out[_vector_entity(name)] = tuple(str(j) for j in range(_width(arr)))
    flags = tuple(runlog.flags)
    if flags:
        out["/flags"] = flags
    out["/timing"] = TIMING_SERIES
    out["/loop"] = LOOP_SERIES
    return out


def layout_width(layout: Layout) -> int:
    """Values per row of all entities of ``layout`` together."""
    return sum(len(keys) for keys in layout.values())


def _vector_entity(name: str) -> str:
    """Entity of a diagnostic with a length other than 1 or 2 (never an axis entity)."""
    return f"{CONTROLLER}/{name}" + ("_" if name in AXES else "")


def entity_blocks(runlog: RunLog, lo: int, hi: int, k_a: np.ndarray, layout: Layout,
                  buffer: np.ndarray | None = None,
                  extra: dict[str, int] | None = None, step: int = 1) -> dict[str, np.ndarray]:
    """Rows ``[lo, hi)`` (every ``step``-th from ``lo``) of every entity of ``layout`` as
    (N, S) float64 C arrays.

    Column j of an entity's block is its series ``layout[entity][j]``; the values are the
    run log's float64 values unchanged (bounds: ``y_d + k_a``, ``y_d - k_a``; ``z1``:
    measured angle - ``y_d``; flags and ``seq`` as 0/1 and integer-valued floats).

    Parameters
    ----------
    buffer
        Flat float64 storage of at least ``N * layout_width(layout)`` values to carve the
        blocks from (one after the other); default: a new one. The recorder passes reused
        storage: fresh memory costs a page fault per 4 KiB, which on a VM is most of the
        work.
    extra
        Entity -> further columns its block gets after its layout's series (left unset:
        the display series, :func:`~twin.recording.display.fill_display`); ``buffer`` then
        needs room for them too.
    step
        Take every this many rows (the viewer's display series: every ``DISPLAY_EVERY``-th).

    Notes
    -----
    Adjacent series that are columns of one run-log matrix are gathered with one
    ``np.take`` per entity rather than one copy per series: every numpy call releases and
    retakes the GIL, and each such hand-over also stalls the control thread.
    """
    n = len(range(lo, hi, step))
    extra = extra or {}
    total = n * (layout_width(layout) + sum(extra.get(e, 0) for e in layout))
    if buffer is None:
        buffer = np.empty(total)
    if buffer.dtype != np.float64 or buffer.ndim != 1 or buffer.size < total:
        raise ValueError(f"buffer must be flat float64 of >= {total} values")
    s = slice(lo, hi, step)
    diagnostics = runlog.diagnostics
    vectors = {_vector_entity(name): name for name in diagnostics}
    out: dict[str, np.ndarray] = {}
    offset = 0
    for entity, keys in layout.items():
        width = len(keys) + extra.get(entity, 0)
        block = buffer[offset:offset + n * width].reshape(n, width)
        offset += n * width
        out[entity] = block
        if entity in vectors:
            arr = diagnostics[vectors[entity]][s]
            block.reshape(arr.shape)[...] = arr
            continue
        _gather(block, [_series_source(runlog, entity, k) for k in keys], s)
        family, _, leaf = entity.rpartition("/")
        if family in DERIVED:
            i = AXES.index(leaf)
            _derive(block, family, keys, k_a[i], runlog.y_d[s, i])
    return out


def _derive(block: np.ndarray, family: str, keys: tuple[str, ...], k_a: float,
            y_d: np.ndarray) -> None:
    """The derived series of one axis's ``/tracking`` or ``/error`` block, in place (the
    block holds ``y_d`` in the bounds' columns and the measured angle in ``z1``'s)."""
    for j, key in enumerate(keys):
        if family == "/tracking" and key in ("upper", "lower"):
            block[:, j] += k_a if key == "upper" else -k_a
        elif family == "/error":
            if key == "z1":
                block[:, j] -= y_d
            else:
                block[:, j] = k_a if key == "upper" else -k_a


def _owner(arr: np.ndarray) -> np.ndarray:
    while isinstance(arr.base, np.ndarray):
        arr = arr.base
    return arr


def _column_of(col: np.ndarray) -> tuple[np.ndarray, int, int] | None:
    """``(matrix, first_row, column)`` where the (N,) view ``col`` is
    ``matrix[first_row:, column]`` of a C-contiguous matrix of its dtype; None otherwise."""
    if col.ndim != 1:
        return None
    owner = _owner(col)
    if (owner is col or owner.ndim != 2 or owner.dtype != col.dtype
            or not owner.flags.c_contiguous or col.strides[0] != owner.strides[0]):
        return None
    start = col.__array_interface__["data"][0] - owner.__array_interface__["data"][0]
    first, column = divmod(start // owner.itemsize, owner.shape[1])
    return owner, first, column


def _gather(block: np.ndarray, columns: list[np.ndarray | None], s: slice) -> None:
    """``block[:, j] = columns[j][s]`` (None: left alone), one copy for every run of
    adjacent columns that come from the same rows of one matrix: a block copy where they
    are its adjacent columns, else one ``np.take`` (float64)."""
    j, m = 0, len(columns)
    while j < m:
        col = columns[j]
        where = None if col is None else _column_of(col)
        if where is None:
            if col is not None:
                block[:, j] = col[s]
            j += 1
            continue
        owner, first, c0 = where
        picked, k = [c0], j + 1
        while k < m and columns[k] is not None:
            nxt = _column_of(columns[k])
            if nxt is None or nxt[0] is not owner or nxt[1] != first:
                break
            picked.append(nxt[2])
            k += 1
        rows = owner[first + s.start:first + s.stop:s.step]
        if k - j == 1:
            block[:, j] = col[s]
        elif picked[-1] - picked[0] == k - j - 1 and picked == sorted(picked):
            block[:, j:k] = rows[:, picked[0]:picked[-1] + 1]   # adjacent: a block copy
        elif owner.dtype == block.dtype:
            np.take(rows, picked, axis=1, out=block[:, j:k], mode="clip")
        else:
            block[:, j:k] = rows[:, picked]
        j = k


def signal_columns(runlog: RunLog, lo: int, hi: int, k_a: np.ndarray,
                   layout: Layout | None = None) -> dict[str, np.ndarray]:
    """Every signal of rows ``[lo, hi)`` as its own (N,) series, keyed ``entity:key``.

    The flat view of :func:`entity_blocks` (what replay's export writes); ``layout``
    defaults to :func:`entity_layout` of ``runlog``.
    """
    layout = entity_layout(runlog) if layout is None else layout
    blocks = entity_blocks(runlog, lo, hi, np.asarray(k_a, dtype=float), layout)
    return {column_name(entity, key): np.ascontiguousarray(blocks[entity][:, j])
            for entity, keys in layout.items() for j, key in enumerate(keys)}


def signal_source(runlog: RunLog, entity: str, key: str) -> np.ndarray:
    """The run log's (N,) array (a view where it is one) of the stored series ``key`` of SI
    ``entity`` (never a derived one: those are rebuilt on read).

    Raises
    ------
    ValueError
        If the run log holds no such series.
    """
    found = (None if key in DERIVED.get(entity.rpartition("/")[0], ())
             else _series_source(runlog, entity, key))
    if found is None:
        raise ValueError(f"the run log holds no series {entity}:{key}")
    return found


#: :func:`_series_source`'s answer for a series the run log does not hold
_NO_SERIES = object()


def _series_source(runlog: RunLog, entity: str, key: str) -> np.ndarray | None:
    """The run log's (N,) array (a view where it is one) that series ``key`` of SI
    ``entity`` is gathered from: the series itself, or for a derived one
    (:data:`~twin.recording.schema.DERIVED`) what it is derived from (the bounds: ``y_d``;
    ``z1``: the measured angle; the error's bounds, constants: None). The one map of
    :func:`entity_blocks` and :func:`signal_source`.

    Raises
    ------
    ValueError
        If the run log holds no such series.
    """
    family, _, leaf = entity.rpartition("/")
    i = AXES.index(leaf) if leaf in AXES else -1
    true, measured = runlog.state_true, runlog.state_measured
    found: object = _NO_SERIES
    if family == "/tracking" and i >= 0:
        y_d = runlog.y_d[:, i]
        found = {"true": true[:, i], "measured": measured[:, i], "y_d": y_d,
                 "upper": y_d, "lower": y_d}.get(key, _NO_SERIES)
    elif family == "/rate" and i >= 0:
        found = {"true": true[:, 2 + i], "measured": measured[:, 2 + i],
                 "y_d": runlog.yd_dot[:, i]}.get(key, _NO_SERIES)
    elif family == "/error" and i >= 0:
        found = {"z1": measured[:, i], "upper": None, "lower": None}.get(key, _NO_SERIES)
    elif family == "/input" and i >= 0 and key in INPUT_SERIES:
        found = getattr(runlog, key)[:, i]
    elif family == "/rotor" and i >= 0 and key in ROTOR_SERIES:
        found = runlog.rotor_speed[:, i]
    elif entity == "/reference/accel" and key in AXES:
        found = runlog.yd_ddot[:, AXES.index(key)]
    elif (entity, key) in (("/timing", "compute_s"), ("/timing", "period_s"), ("/loop", "t"),
                           ("/loop", "seq")):
        found = getattr(runlog, key)
    elif entity == "/flags":
        found = runlog.flags.get(key, _NO_SERIES)
    elif entity == CONTROLLER:
        found = runlog.diagnostics.get(key, _NO_SERIES)
    elif family == CONTROLLER and i >= 0 and key in runlog.diagnostics:
        found = runlog.diagnostics[key][:, i]
    elif family == CONTROLLER and key.isdigit():
        name = entity[len(CONTROLLER) + 1:]
        arr = runlog.diagnostics.get(name[:-1] if name[:-1] in AXES else name)
        if arr is not None:
            found = arr.reshape(len(arr), -1)[:, int(key)]
    if found is _NO_SERIES:
        raise ValueError(f"the run log holds no series {entity}:{key}")
    return found  # type: ignore[return-value]


def host_blocks(runlog: RunLog, lo: int, hi: int, stored: Layout,
                buffer: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Rows ``[lo, hi)`` of every file entity of ``stored`` (entity -> its stored series,
    a hosted one's as full names) as (N, S) float64 C arrays carved from ``buffer`` (flat,
    at least ``N * layout_width(stored)`` values; default: new), gathered straight from the
    run log's arrays: one block copy for every run of adjacent series that are adjacent
    columns of one run-log matrix (:data:`~twin.recording.schema.HOSTED`'s order follows
    the run log's), the values unchanged (flags and ``seq`` as 0/1 and integer floats)."""
    n = hi - lo
    total = n * layout_width(stored)
    if buffer is None:
        buffer = np.empty(total)
    if buffer.dtype != np.float64 or buffer.ndim != 1 or buffer.size < total:
        raise ValueError(f"buffer must be flat float64 of >= {total} values")
    out: dict[str, np.ndarray] = {}
    offset = 0
    for entity, keys in stored.items():
        block = buffer[offset:offset + n * len(keys)].reshape(n, len(keys))
        offset += n * len(keys)
        _gather(block, [signal_source(runlog, *split_key(entity, key)) for key in keys],
                slice(lo, hi))
        out[entity] = block
    return out


def stored_blocks(blocks: dict[str, np.ndarray], layout: Layout, recipe: Recipe,
                  buffer: np.ndarray | None = None,
                  only: tuple[str, ...] | None = None,
                  stored: Layout | None = None) -> dict[str, np.ndarray]:
    """The rows a file holds: ``blocks`` (:func:`entity_blocks` of ``layout``, display
    series filled) less the derived series, the hosted entities' columns in their host's
    rows (:func:`~twin.recording.display.logged_layout`). An entity that keeps every column
    of its block in order is passed on as it is; the others are gathered into ``buffer``
    (flat float64 of at least :func:`stored_width` values a row; default: new), one after
    the other, one slice copy per run of adjacent columns of one block; ``only``: just these
    file entities; ``stored``: the writer's stored layout (default
    :func:`~twin.recording.schema.stored_layout` of ``layout``)."""
    shown = display_keys(recipe)
    n = len(next(iter(blocks.values()))) if blocks else 0
    if buffer is None:
        buffer = np.empty(n * stored_width(layout, recipe, stored))
    out: dict[str, np.ndarray] = {}
    offset = 0
    for entity, keys in logged_layout(layout, recipe, stored).items():
        if only is not None and entity not in only:
            continue
        cols = []
        for key in keys:
            source, leaf = split_key(entity, key)
            si = layout[source]
            cols.append((source, si.index(leaf) if leaf in si
                         else len(si) + shown[source].index(leaf)))
        own = blocks.get(entity)
        if own is not None and len(cols) == own.shape[1] and all(
                src == entity and j == c for c, (src, j) in enumerate(cols)):
            out[entity] = own          # every column, in order: no copy
            continue
        block = buffer[offset:offset + n * len(cols)].reshape(n, len(cols))
        offset += n * len(cols)
        c = 0
        while c < len(cols):           # runs of adjacent columns of one source block
            (source, j), d = cols[c], c + 1
            while d < len(cols) and cols[d] == (source, j + d - c):
                d += 1
            # a strided slice copy: np.take into a slice of the block (not contiguous)
            # buffers through a temporary, several times the cost
            block[:, c:d] = blocks[source][:, j:j + d - c]
            c = d
        out[entity] = block
    return out


def stored_width(layout: Layout, recipe: Recipe, stored: Layout | None = None) -> int:
    """Values per row of the entities :func:`stored_blocks` gathers (those whose rows are
    not their own block's columns in order)."""
    own = with_display(layout, recipe)
    return sum(len(keys) for entity, keys in logged_layout(layout, recipe, stored).items()
               if keys != own.get(entity))


_SCALAR_FIELD_META = {b"rerun:kind": b"data", b"rerun:component": b"Scalars:scalars",
                      b"rerun:archetype": b"rerun.archetypes.Scalars",
                      b"rerun:component_type": b"rerun.components.Scalar"}


def scalar_batch(steps: np.ndarray, times_s: np.ndarray, blocks: dict[str, np.ndarray],
                 components: list[RigComponent] = ()) -> pa.RecordBatch:
    """One Arrow batch holding many multi-series scalar entities (and other components).

    Each entity's column is a ``list<float64>`` (row k: the S values of step k) tagged as
    ``Scalars:scalars`` of that entity; ``RecordingStream.send_record_batch`` splits the
    batch into one chunk per entity, exactly what ``send_columns(path, ...,
    rr.Scalars.columns(scalars=block))`` would give, in one call for all entities. The
    arrays are built from the numpy blocks without Python work per row.

    Parameters
    ----------
    steps
        (N,) control-step indices (the ``step`` timeline).
    times_s
        (N,) run times, s (the ``time`` timeline, stored as integer nanoseconds).
    blocks
        Entity path -> (N, S) (or (N,)) float64 values.
    components
        Further per-step components, one k-vector per row (the 3D rig's transforms and
        arrows, :func:`~twin.recording.rig_geometry.rig_blocks`).
    """
    n = len(steps)
    ns = np.round(np.asarray(times_s, dtype=float) * 1e9).astype(np.int64)
    fields = [pa.field(STEP, pa.int64()), pa.field(TIME, pa.duration("ns"))]
    arrays = [pa.array(np.asarray(steps, dtype=np.int64)), pa.array(ns, type=pa.duration("ns"))]
    offsets: dict[int, pa.Array] = {}

    def offsets_of(width: int) -> pa.Array:
        if width not in offsets:
            offsets[width] = pa.array(np.arange(0, n * width + 1, width, dtype=np.int32))
        return offsets[width]

    for path, block in blocks.items():
        block = np.ascontiguousarray(block, dtype=np.float64)
        values = pa.ListArray.from_arrays(offsets_of(_width(block)),
                                          pa.array(block.reshape(-1)))
        meta = {**_SCALAR_FIELD_META, b"rerun:entity_path": path.encode()}
        fields.append(pa.field(path, values.type, metadata=meta))
        arrays.append(values)
    for path, archetype, component, component_type, block in components:
        block = np.ascontiguousarray(block, dtype=np.float32)
        k = block.shape[1]
        inner = pa.FixedSizeListArray.from_arrays(
            pa.array(block.reshape(-1)), type=pa.list_(pa.field("item", pa.float32(),
                                                                nullable=False), k))
        values = pa.ListArray.from_arrays(offsets_of(1), inner)
        meta = {b"rerun:kind": b"data", b"rerun:component": component.encode(),
                b"rerun:archetype": archetype.encode(),
                b"rerun:component_type": component_type.encode(),
                b"rerun:entity_path": path.encode()}
        fields.append(pa.field(f"{path}:{component}", values.type, metadata=meta))
        arrays.append(values)
    return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))


class _Envelope:
    """Min and max of every series of the blocks sent, over bins of ``stride`` rows: what
    the final blueprint's legend placement needs of a run the recorder no longer holds
    (a streaming run log). The stride is chosen from the run's planned rows so that it
    has about ``max_bins`` bins (1024: about 1.8 MB for the paper run's 110 series at the
    planned end, growing with the run from nothing: 1024 bins leave about 300 in each of
    the legend's 30 % windows); a run that goes on beyond them doubles it."""

    def __init__(self, planned_rows: int | None = None, max_bins: int = 1024) -> None:
        self.max_bins = int(max_bins)
        self.stride = max(1, -(-int(planned_rows or 0) // self.max_bins))
        self._parts: dict[str, list[np.ndarray]] = {}   # entity -> [(k, 2, S) min/max]
        self._first: dict[str, int] = {}                # entity -> first bin
        self._open: dict[str, np.ndarray] = {}          # entity -> (2, S) of the open bin
        self.bins = 0                                   # bins so far (the last may be open)
        self._rows = 0                                  # rows added

    def add(self, blocks: dict[str, np.ndarray]) -> None:
        """Add the (N, S) blocks of the next N rows (every entity, the same N). Bins are
        rows ``[b * stride, (b + 1) * stride)`` of the run; the last, open one is kept
        apart until it fills (a real-time run sends a few hundred rows at a time)."""
        if not blocks:
            return
        n = len(next(iter(blocks.values())))
        if n == 0:
            return
        s, lo = self.stride, self._rows
        head = min(n, -lo % s)                 # rows that complete the open bin
        full = (n - head) // s                 # whole bins after them
        closes = head > 0 and (lo + head) % s == 0
        for entity, block in blocks.items():
            v = block.reshape(n, -1)
            parts = self._parts.setdefault(entity, [])
            self._first.setdefault(entity, lo // s)
            open_bin = self._open.pop(entity, None)
            if head:
                open_bin = _merge_bin(open_bin, v[:head])
                if closes:
                    parts.append(open_bin[None])
                    open_bin = None
            elif open_bin is not None:          # the open bin ended with the last block
                parts.append(open_bin[None])
                open_bin = None
            if full:
                parts.append(_binned_minmax(v[head:head + full * s].reshape(full, s, -1)))
            if head + full * s < n:
                open_bin = _merge_bin(None, v[head + full * s:])
            if open_bin is not None:
                self._open[entity] = open_bin
            if len(parts) > 64:
                self._parts[entity] = [_stack_padded(parts)]
        self._rows += n
        self.bins = -(-self._rows // s)
        if self.bins > 2 * self.max_bins:
            self._coarsen()

    def _coarsen(self) -> None:
        """Double the stride (a run longer than planned): merge bins pairwise (the open
        bin closes first, a bin of fewer rows)."""
        for entity, open_bin in self._open.items():
            self._parts.setdefault(entity, []).append(open_bin[None])
        self._open = {}
        for entity, parts in self._parts.items():
            v = _stack_padded(parts)
            if len(v) % 2:
                v = np.concatenate([v, np.full((1, *v.shape[1:]), np.nan)])
            pairs = v.reshape(len(v) // 2, 2, 2, -1)
            self._parts[entity] = [np.stack([np.fmin.reduce(pairs[:, :, 0], axis=1),
                                             np.fmax.reduce(pairs[:, :, 1], axis=1)], axis=1)]
            self._first[entity] //= 2
        self.stride *= 2
        self.bins = -(-self._rows // self.stride)

    def data(self) -> dict[str, np.ndarray]:
        """Entity -> (2 * bins, S) values: each bin's min and max rows, in time order
        (before an entity's first row: NaN)."""
        out = {}
        parts_of = {e: [*self._parts.get(e, []), *([self._open[e][None]] if e in self._open
                                                     else [])] for e in self._first}
        lengths = {e: len(_stack_padded(p)) for e, p in parts_of.items() if p}
        total = max((self._first[e] + lengths[e] for e in lengths), default=0)
        for entity in lengths:
            v = _stack_padded(parts_of[entity])
            full = np.full((total, *v.shape[1:]), np.nan)
            full[total - len(v):] = v   # every entity runs to the last row
            out[entity] = full.reshape(2 * total, -1)
        return out


#: Longest envelope bin, rows, whose min/max is taken by a loop over its rows.
_LOOP_STRIDE = 32


def _binned_minmax(w: np.ndarray) -> np.ndarray:
    """(bins, 2, S) min and max (NaN ignored) of ``w`` (bins, stride, S) over its rows.

    Short bins (a run's first minutes: ``stride`` <= :data:`_LOOP_STRIDE` rows) take one
    ``fmin``/``fmax`` per row of a bin over all bins at once: ``np.fmin.reduce(w, axis=1)``
    gives the same values but walks the few series of a row in its inner loop, about 3x
    slower on these blocks (S of 2-9; so is writing into strided halves of one output).
    Long bins (an hour's run: thousands of rows) take the reduce, which is then the faster
    (the loop would be thousands of numpy calls a send)."""
    if w.shape[1] > _LOOP_STRIDE:
        return np.stack([np.fmin.reduce(w, axis=1), np.fmax.reduce(w, axis=1)], axis=1)
    lo = w[:, 0].copy()
    hi = lo.copy()
    for j in range(1, w.shape[1]):
        np.fmin(lo, w[:, j], out=lo)
        np.fmax(hi, w[:, j], out=hi)
    return np.stack([lo, hi], axis=1)


def _merge_bin(open_bin: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """(2, S) min and max of ``rows`` (k, S) and of ``open_bin`` (None: none yet)."""
    lo, hi = np.fmin.reduce(rows, axis=0), np.fmax.reduce(rows, axis=0)
    if open_bin is not None:
        if open_bin.shape[1] < lo.shape[0]:   # series appended since
            open_bin = np.concatenate(
                [open_bin, np.full((2, lo.shape[0] - open_bin.shape[1]), np.nan)], axis=1)
        lo, hi = np.fmin(lo, open_bin[0]), np.fmax(hi, open_bin[1])
    return np.stack([lo, hi])


def _stack_padded(parts: list[np.ndarray]) -> np.ndarray:
    """Concatenate (k, 2, S) parts whose S grew (series appended): NaN-padded on the right."""
    width = max(p.shape[2] for p in parts)
    return np.concatenate([p if p.shape[2] == width else np.concatenate(
        [p, np.full((*p.shape[:2], width - p.shape[2]), np.nan)], axis=2) for p in parts])


class Recorder:
    """Streams a :class:`~twin.run.runlog.RunLog` to a rerun recording while the loop runs.

    Parameters
    ----------
    rec
        Destination stream (its sinks are set by the caller, e.g. :func:`recorder_for_cli`).
    model_params
        Plant parameters used to build the 3D rig from the MJCF; default: the ``plant``
        of the run's metadata.
    backlash
        Build the model with the gear slack (only the visible geoms are drawn either way).
    chunk_rows
        Largest number of rows per chunk sent.
    flush_interval_s
        The background thread sends whatever is final this often, s, and flushes it to
        the file, so a killed run loses about this much (on the paper run 0.1 s and 0.5 s
        measured no cheaper: each send has a fixed cost, and what is left at the stop is
        sent and encoded while the caller waits).
    close_on_finish
        Flush and disconnect ``rec`` in :meth:`finish` (the file is then complete).
    rig_every
        The 3D rig (hinge transforms, thrust arrows) is logged every this many steps and
        at the last step; the scalar signals are logged every step.
    live
        A viewer watches the stream: it gets a first blueprint with the first rows (it
        lays the run out at once). A stream no viewer watches gets it with the first rows
        sent :data:`FIRST_BLUEPRINT_S` after the start (a writer killed later leaves a
        laid-out file), a run that ends sooner none. The blueprint with legends placed on
        the whole run follows at :meth:`finish` and is the last one, the one the viewer
        opens.

    Notes
    -----
    :meth:`update` is the only call on the control thread per step: it stores an
    integer. The sender thread holds the GIL while it slices the run log into blocks
    and builds the Arrow batch (about 1 ms per 5000 rows, numpy only); rerun encodes and
    writes the chunks on its own threads, without the GIL.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        model_params: HeliParams | None = None,
        backlash: bool = True,
        chunk_rows: int = CHUNK_ROWS,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        close_on_finish: bool = True,
        rig_every: int = RIG_EVERY,
        live: bool = False,
    ) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        if not 0.0 < flush_interval_s < float("inf"):
            raise ValueError(f"flush_interval_s must be finite and > 0, got {flush_interval_s}")
        self.rec = rec
        self.model_params = model_params
        self.backlash = backlash
        self.chunk_rows = int(chunk_rows)
        self.flush_interval_s = float(flush_interval_s)
        self.close_on_finish = close_on_finish
        self.rig_every = max(1, int(rig_every))
        #: the file sink writes an RRD footer (recorder_for_cli's ``footer``)
        self.footer = True
        self._final = False
        # rotor spin angles of the 3D view: the measured rotor speeds integrated over the
        # run (rad), and the time of the last row integrated (s)
        self._spin_angle = np.zeros(2)
        self._spin_t: float | None = None
        self._runlog: RunLog | None = None
        self._k_a = np.full(2, np.inf)
        self._geometry: RigGeometry | None = None
        self._meta: dict[str, Any] = {}
        self._recipe: Recipe = {}
        self._blueprint_sent = False
        self._t0 = time.monotonic()     # the start (the first blueprint's clock)
        self.live = live
        self._ready = 0          # rows [0, _ready) are final (written by the control thread)
        self._sent = 0           # rows [0, _sent) have been sent
        self._with_true: bool | None = None   # decided on the first chunk
        self._layout: Layout = {}
        #: file entities that hold only display series (sent every DISPLAY_EVERY-th step)
        self._display_only: tuple[str, ...] = ()
        #: every display series is in a display-only entity (/4)
        self._display_apart = False
        #: file entity -> the stored series its rows hold, grown append-only (stored_json)
        self._stored: Layout = {}
        self._pools: dict[type, list[np.ndarray]] = {np.float64: [], np.float32: []}
        self._reader: int | None = None      # our reader id of a streaming run log
        self._envelope = _Envelope()         # what legend placement needs of a streamed run
        #: the same of the display-only entities, over the rows sent of them
        self._shown_envelope = _Envelope()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._finished = False
        self.error: BaseException | None = None

    @property
    def layout(self) -> Layout:
        """Entity path -> series keys of what has been sent so far."""
        return dict(self._layout)

    # ------------------------------------------------------------------ StepSink
    def start(self, meta: dict[str, Any], runlog: RunLog) -> None:
        """Log the static metadata and the rig, and start the background sender."""
        self._runlog = runlog
        self._t0 = time.monotonic()
        attach = getattr(runlog, "attach", None)   # a streaming log keeps what we did not send
        self._reader = None if attach is None else attach()
        capacity = getattr(runlog, "capacity", None)
        self._envelope = _Envelope(capacity)
        self._shown_envelope = _Envelope(None if capacity is None
                                         else capacity // DISPLAY_EVERY + 1)
        k_a = meta.get("k_a")
        self._k_a = np.full(2, np.inf) if k_a is None else np.asarray(k_a, dtype=float)
        rec = self.rec
        rec.log(META_RUN, rr.AnyValues(run_json=json.dumps(meta), schema=SCHEMA), static=True)
        self._meta = meta
        rec.log(META_TEXT, rr.TextDocument(summary_markdown(meta),
                                           media_type=rr.MediaType.MARKDOWN), static=True)
        # on this thread, before the loop: done by the sender thread the same Python work
        # would cost more (measured), fighting the control loop for the GIL
        try:
            self._start_rig(meta)
        except _RIG_ERRORS as exc:  # the 3D view is a nicety: a bad model never stops a run
            log.warning("3D rig not recorded: %s", exc)
            self._geometry = None
        self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)  # the metadata is on disk before step 0
        self._thread = threading.Thread(target=self._run, name="heli2dof-recorder", daemon=True)
        self._thread.start()

    def update(self, n: int) -> None:
        """Step ``n`` (0-based) is stored; rows ``[0, n)`` are final (tau of row n is not)."""
        self._ready = n

    def send_pending(self) -> None:
        """Send every final row now (the background sender does so every
        ``flush_interval_s``; safe from any thread)."""
        self._send_ready()

    def finish(self, result: RunResult) -> None:
        """Send every remaining row and the outcome, then close the stream."""
        if self._finished:
            return
        self._finished = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        runlog = self._runlog
        try:
            if runlog is not None:
                self._ready = runlog.n
                self._final = True
                self._send_ready()
            outcome = {"steps": int(result.steps), "stopped_early": bool(result.stopped_early),
                       "stop_reason": str(result.stop_reason), "wall_s": float(result.wall_s),
                       "period_s": float(result.period),
                       "takeoff_steps": int(getattr(result, "takeoff_steps", 0)),
                       "error": None if result.error is None else repr(result.error),
                       "recorder_error": None if self.error is None else repr(self.error),
                       # False: written without an RRD footer on purpose (FOOTER_MAX_S)
                       "footer": self.footer}
            summary = None
            if runlog is not None:
                summary = summarize(result, self._k_a)
                outcome["summary"] = summary
            self.rec.log(META_OUTCOME, rr.AnyValues(outcome_json=json.dumps(outcome)),
                         static=True)
            self.rec.log(META_TEXT, rr.TextDocument(
                summary_markdown(self._meta, summary, outcome),
                media_type=rr.MediaType.MARKDOWN), static=True)
            self._send_final_blueprint()
        finally:
            if self._reader is not None and runlog is not None:
                runlog.detach(self._reader)
                self._reader = None
            if self.close_on_finish:
                self.close()

    def abandon(self, meta: dict[str, Any], error: BaseException) -> None:
        """Close a recording whose run failed before :meth:`start` (the rig never opened):
        the file keeps the run's metadata and a stop record of no steps, so that replay
        reads it and says why. Does nothing once the recorder has started."""
        if self._finished or self._thread is not None:
            return
        self._finished = True
        try:
            self.rec.log(META_RUN, rr.AnyValues(run_json=json.dumps(meta), schema=SCHEMA),
                         static=True)
            outcome = {"steps": 0, "stopped_early": True,
                       "stop_reason": f"did not start: {type(error).__name__}: {error}",
                       "wall_s": 0.0, "period_s": meta.get("control_period_s"),
                       "error": repr(error), "recorder_error": None}
            self.rec.log(META_OUTCOME, rr.AnyValues(outcome_json=json.dumps(outcome)),
                         static=True)
        finally:
            self.close()

    def close(self) -> None:
        """Flush and disconnect the stream (idempotent)."""
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:  # rerun's flush timeout or a failed sink
            log.error("flushing the recording failed: %s", exc)
        self.rec.disconnect()

    # ------------------------------------------------------------------ internals
    def _start_rig(self, meta: dict[str, Any]) -> None:
        from twin.plant.model_builder import build_model
        from twin.plant.params import HeliParams

        params = self.model_params
        if params is None and isinstance(meta.get("plant"), dict):
            params = HeliParams.from_dict(meta["plant"], origin="run metadata")
        if params is None:
            return
        model = build_model(params, backlash=bool(meta.get("backlash", self.backlash)))
        self._geometry = rig_geometry(model)
        log_rig_static(self.rec, self._geometry)

    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            try:
                self._send_ready()
            # the sender thread's last resort: whatever went wrong is logged, kept in
            # self.error and reported by finish() (/meta/outcome's recorder_error); the run
            # goes on, since a recording must never stop the rig's loop
            except Exception as exc:  # noqa: BLE001  thread's last resort, reported by finish()
                log.error("recorder failed to send rows: %s", exc)
                self.error = exc
                if self._reader is not None and self._runlog is not None:
                    self._runlog.detach(self._reader)   # the run log must not wait for us
                    self._reader = None
                return
            try:  # down to the file: what a SIGKILL finds there is what it keeps
                self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as exc:  # rerun's flush timeout (a slow disk): the next
                # flush retries
                log.warning("recording not yet flushed to its file: %s", exc)

    def _send_ready(self) -> None:
        with self._lock:
            ready = self._ready
            while self._sent < ready:
                hi = min(ready, self._sent + self.chunk_rows)
                self._send_rows(self._sent, hi)
                self._sent = hi
            if self._reader is not None and self._runlog is not None:
                self._runlog.release(self._reader, self._sent)

    def _update_layout(self, runlog: RunLog, lo: int, hi: int) -> Layout:
        """The layout for rows ``[lo, hi)``; logs the names and ``/meta/layout`` on change."""
        if self._with_true is None:  # a real rig never reports the true state
            self._with_true = bool(np.isfinite(runlog.state_true[lo:hi]).any())
        layout = entity_layout(runlog, with_true=self._with_true)
        if layout != self._layout:  # the first chunk, or a diagnostic/flag appeared
            old = logged_layout(self._layout, self._recipe, self._stored)
            self._recipe = display_recipe(layout, self._k_a)
            # append-only: a series that appears mid-run goes after its host's others
            stored = grown_layout(self._stored, stored_layout(layout))
            both = logged_layout(layout, self._recipe, stored)
            changed = {e: k for e, k in both.items() if old.get(e) != k}
            self.rec.send_record_batch(style_batch(changed), index=None)
            # layout_json: the SI signals (export, replay); stored_json: the series each
            # file entity's rows hold, display_json: the display series after them;
            # derived_json: what the reader rebuilds the derived series from
            self.rec.log(META_LAYOUT, rr.AnyValues(
                layout_json=json.dumps(layout), schema=SCHEMA,
                stored_json=json.dumps(stored),
                display_json=json.dumps(logged_display(layout, self._recipe)),
                derived_json=json.dumps({"k_a": [float(v) for v in self._k_a]})),
                static=True)
            # rr.log is batched, send_record_batch is not: the layout must reach the file
            # before the rows it names, or a killed run leaves rows nobody can name
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            self._layout, self._stored = layout, stored
            self._display_only = tuple(e for e in both if e not in stored)
            # /4: every display series in rows of its own (a test writes /3 files)
            self._display_apart = not any(
                e in stored for e in logged_display(layout, self._recipe))
        if not self._blueprint_sent and (self.live or time.monotonic() - self._t0
                                         >= FIRST_BLUEPRINT_S):
            self._send_blueprint(layout)   # a live viewer's layout; a killed run's file's
        return layout

    def _send_blueprint(self, layout: Layout,
                        data: dict[str, np.ndarray] | None = None) -> None:
        """The default blueprint for the entities of ``layout`` (sent with the first rows;
        the final one, with legends placed on the whole run's ``data``, follows at the
        finish and is the file's last, the one the viewer opens)."""
        both = logged_layout(layout, self._recipe, self._stored) if layout else None
        camera = None if self._geometry is None else rig_camera(self._geometry)
        self.rec.send_blueprint(default_blueprint(both, camera, data), make_active=True,
                                make_default=True)
        self._blueprint_sent = True

    def _send_final_blueprint(self) -> None:
        runlog, layout = self._runlog, self._layout
        data = None
        if runlog is not None and layout and runlog.n > 0:
            try:
                if hasattr(runlog, "attach"):   # streamed: the envelope of what was sent
                    # a display entity's legend avoids what the viewer draws of it:
                    # the rows sent (every DISPLAY_EVERY-th); no panel mixes the two
                    data = {**self._envelope.data(), **self._shown_envelope.data()}
                else:
                    data = entity_blocks(runlog, 0, runlog.n, self._k_a, layout,
                                         extra=recipe_widths(self._recipe))
                    fill_display(data, layout, self._recipe)
                    data = stored_blocks(data, layout, self._recipe, stored=self._stored)
            except (ValueError, IndexError, KeyError) as exc:  # the legends' places are a
                # nicety: a layout that changed shape under the envelope never stops a finish
                log.warning("legend placement skipped: %s", exc)
        self._send_blueprint(layout, data)

    def _buffer(self, size: int, dtype: type) -> np.ndarray:
        """Flat storage of ``size`` values that nothing else references any more.

        The blocks handed to rerun are zero-copy views of such a buffer; rerun holds them
        until it has encoded the chunks. A buffer whose only references are the pool's is
        free again (reference count), so it is reused: fresh memory would cost a page
        fault per 4 KiB, most of the sender's work on a VM.
        """
        pool = self._pools[dtype]
        for i in range(len(pool)):
            # references: the pool list and getrefcount's argument
            if sys.getrefcount(pool[i]) <= 2:
                if pool[i].size >= size:
                    return pool[i][:size]
                pool.pop(i)
                break
        buf = np.empty(size + size // 4, dtype=dtype)  # headroom: chunks vary in size
        if len(pool) < _POOL_BUFFERS:
            pool.append(buf)
        return buf[:size]

    def _send_rows(self, lo: int, hi: int) -> None:
        """Send the run's rows ``[lo, hi)`` in one batch."""
        runlog = self._runlog
        assert runlog is not None
        gather = getattr(runlog, "gather", None)
        if gather is not None:   # a streamed log: one piece, copied where it spans chunks
            block, first = gather(lo, hi)
            self._send_block(block, first, lo, hi, final=self._final and hi == runlog.n)
            return
        self._send_block(runlog, 0, lo, hi, final=self._final and hi == runlog.n)

    def _send_block(self, runlog: RunLog, first: int, lo: int, hi: int, final: bool) -> None:
        """Send the run's rows ``[lo, hi)``: rows ``[lo - first, hi - first)`` of the
        run-log block ``runlog``; ``final``: ``hi - 1`` is the run's last row."""
        a, b = lo - first, hi - first
        layout = self._update_layout(runlog, a, b)
        steps = np.arange(lo, hi, dtype=np.int64)
        # the display series every DISPLAY_EVERY-th step and the last one (/4)
        shown_rows = _sparse_rows(lo, hi, DISPLAY_EVERY, final)
        if self._display_apart:
            blocks, shown = self._stored_rows(runlog, a, b, layout, shown_rows - first)
        else:
            blocks, shown = self._hosted_display_rows(runlog, a, b, layout, shown_rows - lo)
        if hasattr(self._runlog, "attach"):   # streamed: keep what the legends need (of the
            self._envelope.add(blocks)         # display entities: the rows sent, a tenth)
            self._shown_envelope.add(shown)
        batch = scalar_batch(steps, runlog.t[a:b], blocks)
        del blocks
        self.rec.send_record_batch(batch, index=[STEP, TIME])
        # the 3D rig every rig_every-th step, and the last step of the run (with the
        # display series in its batch where they share the rows)
        rows = _sparse_rows(lo, hi, self.rig_every, final)
        if self._geometry is None or not np.array_equal(rows, shown_rows):
            if shown and len(shown_rows):
                self.rec.send_record_batch(scalar_batch(shown_rows, runlog.t[shown_rows - first],
                                                        shown), index=[STEP, TIME])
            shown = {}
        if self._geometry is None:
            return
        spin = self._spin_angles(runlog, a, b) if runlog.rotor_speed_measured else None
        if len(rows) == 0:
            return
        local = rows - first
        true = runlog.state_true[local, :2]
        measured = runlog.state_measured[local, :2]
        angles = np.where(np.isfinite(true), true, measured) if self._with_true else measured
        joints = {"pitch": angles[:, 0], "yaw": angles[:, 1]}
        if spin is not None:   # the rotors spin on their hinges (the physical structure)
            joints["main_rotor_spin"] = spin[rows - lo, 0]
            joints["tail_rotor_spin"] = spin[rows - lo, 1]
        rig = rig_blocks(self._geometry, joints,
                         runlog.tau[local],
                         self._buffer(len(rows) * rig_width(self._geometry), np.float32))
        batch = scalar_batch(rows, runlog.t[local], shown, rig)
        del rig
        self.rec.send_record_batch(batch, index=[STEP, TIME])

    def _stored_rows(self, runlog: RunLog, a: int, b: int, layout: Layout, shown: np.ndarray
                     ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(file entity -> its stored rows ``[a, b)`` of ``runlog``, display entity -> its
        rows at the local rows ``shown``) where every display series has entities of its own
        (``/4``): the stored SI series only at every row (no derived series, which the reader
        rebuilds, no display copies), and the display series, with the derived ones they
        scale, at the rows sent of them (a tenth: ``shown`` is every ``DISPLAY_EVERY``-th row
        from its first, and perhaps the run's last)."""
        # what the file holds: the stored series in their host's rows, straight from the
        # run log's arrays (a block copy per run of adjacent run-log columns)
        blocks = host_blocks(runlog, a, b, self._stored,
                             self._buffer((b - a) * layout_width(self._stored), np.float64))
        if not len(shown):
            return blocks, {}
        sources = {e: layout[e] for e in self._recipe}
        extra = recipe_widths(self._recipe)
        parts = []
        grid = shown if len(shown) < 2 or shown[-1] - shown[-2] == DISPLAY_EVERY else shown[:-1]
        spans = [(int(grid[0]), int(grid[-1]) + 1, DISPLAY_EVERY)] if len(grid) else []
        if len(grid) < len(shown):    # the run's last row, off the grid
            spans.append((int(shown[-1]), int(shown[-1]) + 1, 1))
        for lo, hi, step in spans:
            part = entity_blocks(runlog, lo, hi, self._k_a, sources, extra=extra, step=step)
            # the viewer's degrees, after the SI series of their entity (not in /meta/layout's
            # layout_json: export and replay stay SI)
            fill_display(part, sources, self._recipe)
            parts.append(stored_blocks(part, sources, self._recipe, only=self._display_only))
        shown_blocks = parts[0] if len(parts) == 1 else {
            e: np.concatenate([p[e] for p in parts]) for e in parts[0]}
        return blocks, shown_blocks

    def _hosted_display_rows(self, runlog: RunLog, a: int, b: int, layout: Layout,
                             shown: np.ndarray
                             ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """As :meth:`_stored_rows` where some display series ride in the rows of a stored
        entity (``/3``): every series at every row, the display entities' at ``shown``
        (rows of the block, 0 = ``a``)."""
        n = b - a
        extra = recipe_widths(self._recipe)
        width = n * (layout_width(layout) + sum(extra.values()))
        stored = self._stored
        buffer = self._buffer(width + n * stored_width(layout, self._recipe, stored),
                              np.float64)
        blocks = entity_blocks(runlog, a, b, self._k_a, layout, buffer[:width], extra)
        fill_display(blocks, layout, self._recipe)
        blocks = stored_blocks(blocks, layout, self._recipe, buffer[width:], stored=stored)
        return blocks, {e: blocks.pop(e)[shown] for e in self._display_only if e in blocks}

    def _spin_angles(self, runlog: RunLog, lo: int, hi: int) -> np.ndarray:
        """(hi - lo, 2) rotor angles, rad: the measured rotor speeds integrated in time
        (rectangles, from the run's first row), continued across the recorder's chunks."""
        w = np.nan_to_num(runlog.rotor_speed[lo:hi])
        t = np.asarray(runlog.t[lo:hi], dtype=float)
        dt = np.diff(t, prepend=t[0] if self._spin_t is None else self._spin_t)
        angle = self._spin_angle + np.cumsum(w * dt[:, None], axis=0)
        self._spin_angle, self._spin_t = angle[-1].copy(), float(t[-1])
        return angle


def _sparse_rows(lo: int, hi: int, every: int, final: bool) -> np.ndarray:
    """The rows of ``[lo, hi)`` that are multiples of ``every``, and ``hi - 1`` where
    ``final`` (the run's last row)."""
    rows = np.arange(-(-lo // every) * every, hi, every, dtype=np.int64)
    if final and (len(rows) == 0 or rows[-1] != hi - 1):
        rows = np.append(rows, hi - 1)
    return rows


#: What rerun's file sink says on stderr when it is told to write no footer (a WARN of a
#: few lines to the user of a long run: "... LazyStore may not work properly").
_FOOTER_WARNING = b"write_footer=false"


@contextmanager
def _without_footer_warning() -> Iterator[None]:
    """Run the body with stderr (file descriptor 2: rerun's Rust log writes there) held in
    a temporary file, then write back what it got, less rerun's footer warning
    (:data:`_FOOTER_WARNING`, said once by :func:`recorder_for_cli` in our own log). Only
    the call that opens the sinks runs inside, on the thread that builds the recorder;
    another thread's stderr lines of that moment come out after it, none is lost."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):   # no stderr to hold (a closed or unusual one)
        yield
        return
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            held.seek(0)
            kept = [line for line in held.read().splitlines(keepends=True)
                    if _FOOTER_WARNING not in line]
            if kept:
                os.write(2, b"".join(kept))


def recorder_for_cli(
    rrd_path: Path | None,
    spawn: bool = False,
    connect: str | None = None,
    model_params: HeliParams | None = None,
    *,
    recording_id: str | None = None,
    chunk_rows: int = CHUNK_ROWS,
    flush_interval_s: float = FLUSH_INTERVAL_S,
    rig_every: int = RIG_EVERY,
    footer: bool = True,
) -> Recorder:
    """A :class:`Recorder` on a fresh stream writing to a file and/or a viewer.

    Parameters
    ----------
    rrd_path
        ``.rrd`` file to write (parent folders are created), or None.
    spawn
        Start a rerun viewer and stream to it live.
    connect
        gRPC URL of a running viewer (``rerun+http://127.0.0.1:9876/proxy``).
    model_params
        Plant parameters for the 3D rig.
    recording_id
        rerun recording id (default: a random UUID).
    footer
        Close the file with an RRD footer (its chunk manifest is held in memory for the
        whole run: False for runs longer than :data:`FOOTER_MAX_S`, see there).

    Raises
    ------
    RecordingError
        If no destination is given or the file cannot be created.
    """
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
    sinks: list[Any] = []
    if rrd_path is not None:
        path = Path(rrd_path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(f"cannot create the folder of {path}: {exc}") from None
        sinks.append(rr.FileSink(str(path), write_footer=bool(footer)))
    urls: list[str | None] = []
    if spawn:
        rec.spawn(connect=False)
        urls.append(None)
    if connect is not None and connect not in urls:
        urls.append(connect)
    sinks += [rr.GrpcSink() if url is None else rr.GrpcSink(url) for url in urls]
    if not sinks:
        raise RecordingError("a recorder needs a file (rrd_path), spawn or connect")
    try:
        with _without_footer_warning():  # the blueprint follows with the rows (Recorder)
            rec.set_sinks(*sinks)
    except (RuntimeError, ValueError, OSError) as exc:  # rerun: "Failed to create file", a
        # URL it cannot parse
        raise RecordingError(f"cannot open the recording sinks: {exc}") from None
    if rrd_path is not None and not footer:
        log.info("%s: written without an RRD footer (a long run: its chunk manifest would "
                 "grow the writer's memory all run); `heli2dof replay %s --repair` writes a "
                 "copy with one", rrd_path, rrd_path)
    recorder = Recorder(rec, model_params=model_params, chunk_rows=chunk_rows,
                        flush_interval_s=flush_interval_s, rig_every=rig_every,
                        live=bool(urls))
    recorder.footer = bool(footer) or rrd_path is None
    return recorder
