"""Offline replay of heli2dof recordings: read back, export, re-simulate, re-control.

Everything is read from the ``.rrd`` itself with rerun's own reader
(``rerun.chunk.RrdReader``), never from a side file:

* :func:`load_recording` returns a :class:`Recording` (metadata, the entity layout and
  every signal, aligned on the ``step`` timeline), or raises
  :class:`~twin.recording.recorder.RecordingError` for a missing, corrupt or foreign
  file, or one with another layout than ``heli2dof.recording/2``. An unfinished file (no
  RRD footer: its writer was killed) is read with a warning, every complete chunk
  recovered;
* :func:`stream_recording` opens the same file as a :class:`RecordingStream`: its metadata,
  layout and steps, and its signals in batches of steps, one chunk in memory at a time
  (``replay --export``);
* :func:`repair_recording` writes a finished copy of an unfinished file with rerun's own
  reader and writer (``rerun rrd merge``);
* :func:`export_recording` writes one column per signal, named
  ``<entity path>:<series key>`` (``/input/pitch:tau``), plus the ``step`` and ``time_s``
  columns to CSV or Parquet, from a recording or, batch by batch, from a stream;
* :func:`resimulate` drives a fresh :class:`~twin.plant.twin.Twin` with the recorded commands
  from the recorded initial state and measures the divergence per axis;
* :func:`recontrol` runs a controller over the recorded measured states and references
  and compares its commands with the recorded ones (log-replay testing).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
import rerun.chunk as rrc

from twin.plant.params import HeliParams
from twin.recording.recorder import (
    APP_ID,
    AXES,
    META_LAYOUT,
    META_OUTCOME,
    META_RUN,
    SCHEMA,
    STEP,
    TIME,
    RecordingError,
    column_name,
    scalar_batch,
)
from twin.recording.schema import DERIVED, SCHEMA_2, SCHEMAS_READ, signal_of

__all__ = ["Recording", "RecordingStream", "load_recording", "stream_recording",
           "repair_recording", "has_footer",
           "rerun_executable",
           "export_recording", "export_table", "ResimResult", "resimulate",
           "write_resim_recording", "RecontrolResult", "recontrol", "RecordingError"]

log = logging.getLogger(__name__)

_SCALARS = "Scalars:scalars"
#: Entity whose ``time`` timeline gives :attr:`Recording.time_s` (in a ``/3`` file: the
#: entity whose rows hold its series).
_TIME_ENTITY = "/loop"


class _RecordedRun:
    """What a recording read whole (:class:`Recording`) and one streamed
    (:class:`RecordingStream`) both say from the same two fields: ``steps`` (the recorded
    control steps) and ``layout`` (entity path -> series keys)."""

    steps: np.ndarray
    layout: dict[str, tuple[str, ...]]

    @property
    def n(self) -> int:
        """Number of recorded steps."""
        return int(len(self.steps))

    @property
    def signal_names(self) -> list[str]:
        """``<entity>:<key>`` of every signal, in layout order."""
        return list(dict.fromkeys(column_name(e, k) for e, keys in self.layout.items()
                                  for k in keys))


@dataclass
class Recording(_RecordedRun):
    """A heli2dof recording read back from an ``.rrd`` file.

    Attributes
    ----------
    path
        The file.
    application_id, recording_id
        rerun store identity.
    meta
        The run metadata (``/meta/run``): parameters, controller settings, k_a, ...
    outcome
        ``/meta/outcome`` (steps, stop reason, ...), or None if the writer never got there.
    layout
        Entity path -> series keys (``/meta/layout``).
    unfinished
        The file had no RRD footer (its writer was killed); what it holds was recovered.
    steps
        (N,) control-step indices present in the recording (0..N-1 for a whole run).
    time_s
        (N,) run time of each step, s (the ``time`` timeline, integer nanoseconds).
    signals
        Signal name ``<entity>:<key>`` (e.g. ``/input/pitch:tau``) -> (N,) float64 series
        aligned with ``steps`` (NaN where absent), in layout order.
    """

    path: Path
    application_id: str
    recording_id: str
    meta: dict[str, Any]
    outcome: dict[str, Any] | None
    steps: np.ndarray
    time_s: np.ndarray
    layout: dict[str, tuple[str, ...]] = field(default_factory=dict)
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    unfinished: bool = False

    def signal(self, name: str) -> np.ndarray:
        """The series ``<entity>:<key>``; all-NaN if the recording lacks it."""
        values = self.signals.get(name)
        return np.full(self.n, np.nan) if values is None else values

    def pair(self, fmt: str) -> np.ndarray:
        """(N, 2) [pitch, yaw] series from a name template with ``{ax}``
        (``"/input/{ax}:tau"``)."""
        return np.column_stack([self.signal(fmt.format(ax=ax)) for ax in AXES])

    def entity(self, path: str) -> np.ndarray:
        """(N, S) block of an entity, columns in the order of ``layout[path]``."""
        keys = self.layout.get(path, ())
        return np.column_stack([self.signal(column_name(path, k)) for k in keys]) \
            if keys else np.zeros((self.n, 0))

    def state(self, kind: str) -> np.ndarray:
        """(N, 4) ``true`` or ``measured`` state [theta, psi, theta_dot, psi_dot]."""
        return np.column_stack([self.pair(f"/tracking/{{ax}}:{kind}"),
                                self.pair(f"/rate/{{ax}}:{kind}")])

    def plant(self) -> HeliParams:
        """The plant parameter set the run used."""
        return self._params("plant")

    def nominal(self) -> HeliParams:
        """The controller's nominal parameter set."""
        return self._params("nominal")

    def _params(self, key: str) -> HeliParams:
        data = self.meta.get(key)
        if not isinstance(data, dict):
            raise RecordingError(f"{self.path}: the metadata holds no '{key}' parameter set")
        return HeliParams.from_dict(data, origin=f"{self.path}:{META_RUN}.{key}")


def _static_json(rb: pa.RecordBatch, column: str, path: Path, entity: str) -> dict[str, Any]:
    try:
        text = rb.column(column).to_pylist()[-1][0]
        value = json.loads(text)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: {entity} is not valid metadata: {exc}") from None
    if not isinstance(value, dict):
        raise RecordingError(f"{path}: {entity} is not a JSON object")
    return value


def _static_text(rb: pa.RecordBatch, column: str) -> str | None:
    if column not in rb.schema.names:
        return None
    try:
        return str(rb.column(column).to_pylist()[-1][0])
    except (IndexError, TypeError):
        return None


def _check_schema(path: Path, schema: str | None, where: str) -> None:
    if schema in SCHEMAS_READ:
        return
    found = "no layout tag" if schema is None else f"layout {schema!r}"
    raise RecordingError(f"{path}: unsupported heli2dof recording ({found} at {where}); this "
                         f"version reads {' and '.join(map(repr, SCHEMAS_READ))} only. "
                         "Re-record the run with this version.")


def _scalar_column(rb: pa.RecordBatch, path: Path, entity: str) -> pa.Array:
    """A chunk's ``Scalars:scalars`` list column; RecordingError if it holds no lists."""
    col = rb.column(_SCALARS)
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if not pa.types.is_list(col.type) and not pa.types.is_large_list(col.type):
        raise RecordingError(f"{path}: {entity} holds scalars of type {col.type}; not heli2dof")
    return col


def _scalar_width(col: pa.Array) -> int:
    """The widest row of a ``Scalars:scalars`` list column (0 when it has no rows)."""
    if len(col) == 0:
        return 0
    return int(np.diff(col.offsets.to_numpy(zero_copy_only=False).astype(np.int64)).max())


def _scalar_rows(rb: pa.RecordBatch, path: Path, entity: str) -> np.ndarray:
    """(n, w) float64 values of a chunk's ``Scalars:scalars`` list column (NaN-padded
    where rows have fewer values)."""
    col = _scalar_column(rb, path, entity)
    n = len(col)
    offsets = col.offsets.to_numpy(zero_copy_only=False).astype(np.int64)
    values = col.values.to_numpy(zero_copy_only=False).astype(np.float64)
    lengths = np.diff(offsets)
    if n == 0:
        return np.zeros((0, 0))
    w = int(lengths.max())
    if np.all(lengths == w):  # the writer's case: one width per chunk
        return values[offsets[0]:offsets[0] + n * w].reshape(n, w)
    out = np.full((n, w), np.nan)
    for i in range(n):  # rows of another width: only a foreign or hand-made chunk
        out[i, : lengths[i]] = values[offsets[i]:offsets[i + 1]]
    return out


def rerun_executable() -> str:
    """The ``rerun`` command of the installed rerun-sdk wheel (viewer and ``rerun rrd``)."""
    return shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


#: What rerun's reader says about a file without a footer, and about one cut inside a message.
_NO_FOOTER = "no footer"
_CUT_MESSAGE = "exceeds file size"
#: How a finished RRD file ends: rerun's footer trailer, its FourCC then "FOOT" and a
#: 4-byte version (rerun 0.41: ``RRF2FOOT`` followed by 1, 0, 0, 0).
_FOOTER_TRAILER = b"RRF2FOOT"


def has_footer(path: str | Path) -> bool:
    """True if the file ``path`` ends with an RRD footer: its writer finished it (False:
    killed, written without one on purpose, or cut short by a full disk). Reads 16 bytes."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 16))
            return _FOOTER_TRAILER in fh.read()
    except OSError:
        return False


def _read_chunks(path: Path, name: Path | None = None) -> tuple[Any, list[Any], bool]:
    """(store entry, chunks, unfinished) of the first heli2dof recording in ``path``
    (``name``: the path that messages name, default ``path``)."""
    reader, store, unfinished = _open_store(path, name or path)
    try:
        chunks = reader.stream(store=store).to_chunks()
    except (RuntimeError, ValueError, OSError) as exc:
        raise _read_error(name or path, exc) from None
    return store, chunks, unfinished


def _read_error(path: Path, exc: Exception) -> Exception:
    """What a failed read of ``path``'s chunks raises: a cut message or a corrupt file."""
    if _CUT_MESSAGE in str(exc):
        return _CutInsideMessage(str(exc))
    return RecordingError(f"{path}: corrupt recording: {exc}")


def _streamed_chunks(reader: Any, store: Any, path: Path) -> Callable[[], Iterator[Any]]:
    """A fresh pass over the chunks of ``store``, read one at a time, per call."""
    def chunks() -> Iterator[Any]:
        try:
            yield from reader.stream(store=store)
        except (RuntimeError, ValueError, OSError) as exc:
            raise _read_error(path, exc) from None

    return chunks


def _open_store(read_from: Path, path: Path) -> tuple[Any, Any, bool]:
    """(reader, store entry, unfinished) of the first heli2dof recording in ``read_from``
    (``path``: the name messages use)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = rrc.RrdReader(read_from)
            stores = reader.recordings()
        except (RuntimeError, ValueError, OSError) as exc:
            if _CUT_MESSAGE in str(exc):
                raise _CutInsideMessage(str(exc)) from None
            raise RecordingError(f"{path}: not a readable rerun recording (corrupt?): "
                                 f"{exc}") from None
    unfinished = any(_NO_FOOTER in str(w.message) for w in caught)
    if not stores:
        raise RecordingError(f"{path}: holds no recording")
    ours = [s for s in stores if s.application_id == APP_ID]
    if not ours:
        ids = ", ".join(sorted({s.application_id for s in stores}))
        raise RecordingError(f"{path}: not a heli2dof recording (application id: {ids})")
    return reader, ours[0], unfinished


class _CutInsideMessage(RuntimeError):
    """The file ends inside a message (a kill mid-write): rerun's reader refuses it."""


def _a_folder(path: Path) -> str:
    """The message for a folder given where a recording is expected: its newest ``.rrd``."""
    rrds = sorted(path.glob("*.rrd"), key=lambda p: p.stat().st_mtime)
    if not rrds:
        return f"{path}: is a folder with no .rrd recording in it; name a recording file"
    return (f"{path}: is a folder; name one of its {len(rrds)} recordings, e.g. the newest: "
            f"{rrds[-1]}")


def load_recording(path: str | Path) -> Recording:
    """Read a heli2dof ``.rrd`` back with ``rerun.chunk.RrdReader``.

    An unfinished file (no RRD footer: the writer was killed) is read with a warning:
    every complete chunk is recovered (:attr:`Recording.unfinished`). A file without a
    footer whose stop record (``/meta/outcome``) says it was written without one (a long
    run: :data:`~twin.recording.recorder.FOOTER_MAX_S`) is finished: no warning. If
    it ends inside a message, which rerun's reader refuses, a finished copy is made in a
    temporary folder with :func:`repair_recording` and read instead.

    Raises
    ------
    RecordingError
        The file is missing, not an RRD, corrupt, holds no recording, was written by
        another application, lacks the heli2dof metadata, or has another entity layout
        than :data:`SCHEMA`.
    """
    path = _a_recording(path)
    try:
        store, chunks, unfinished = _read_chunks(path)
        recording = _decode(path, store, chunks)
    except _CutInsideMessage:
        with tempfile.TemporaryDirectory(prefix="heli2dof-repair-") as tmp:
            copy = repair_recording(path, Path(tmp) / path.name, check=False)
            store, chunks, _ = _read_chunks(copy, name=path)
            recording = _decode(path, store, chunks)
        unfinished = True
    recording.unfinished = _judge_unfinished(path, unfinished, recording.outcome, recording.n)
    return recording


@contextmanager
def stream_recording(path: str | Path) -> Iterator[RecordingStream]:
    """A heli2dof ``.rrd`` read as :func:`load_recording` reads it, without holding it:
    its metadata, layout and steps after a first pass over the file, and its signals in
    batches of steps (:meth:`RecordingStream.windows`), a second pass with one chunk in
    memory at a time. :func:`export_recording` writes it batch by batch.

    Raises
    ------
    RecordingError
        As :func:`load_recording`, on entering.
    """
    path = _a_recording(path)
    with tempfile.TemporaryDirectory(prefix="heli2dof-repair-") as tmp:
        try:
            reader, store, unfinished = _open_store(path, path)
            stream = RecordingStream.scan(path, store, _streamed_chunks(reader, store, path))
        except _CutInsideMessage:
            copy = repair_recording(path, Path(tmp) / path.name, check=False)
            reader, store, _ = _open_store(copy, path)
            stream = RecordingStream.scan(path, store, _streamed_chunks(reader, store, path))
            unfinished = True
        stream.unfinished = _judge_unfinished(path, unfinished, stream.outcome, stream.n)
        yield stream


def _a_recording(path: str | Path) -> Path:
    """``path``, a file; RecordingError naming a folder's recordings or a missing file."""
    path = Path(path)
    if path.is_dir():
        raise RecordingError(_a_folder(path))
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    return path


def _judge_unfinished(path: Path, unfinished: bool, outcome: dict[str, Any] | None,
                      n: int) -> bool:
    """Whether a recording read without a footer is unfinished, said in the log."""
    if unfinished and (outcome or {}).get("footer") is False:
        # finished, written without a footer on purpose (its stop record says so): a long run
        # (a footer's chunk manifest grows with the run: recorder.FOOTER_MAX_S)
        log.info("%s: no RRD footer (a long run's recording); `heli2dof replay %s --repair` "
                 "writes a copy with one", path, path)
        return False
    if unfinished:
        log.warning("%s: unfinished recording (no RRD footer: its writer was killed); read "
                    "%d steps, every complete chunk. `heli2dof replay %s --repair` writes a "
                    "finished copy", path, n, path)
    return unfinished


def repair_recording(path: str | Path, out: str | Path | None = None, *,
                     check: bool = True) -> Path:
    """Write a finished copy of ``path`` (with an RRD footer) using rerun's own reader and
    writer, ``rerun rrd merge --continue-on-error``: every complete message is kept, the
    recording and its blueprint, a message cut short by the kill is dropped.

    Parameters
    ----------
    path
        A recording, usually one whose writer was killed.
    out
        Where to write the copy (default ``RUN.repaired.rrd`` beside ``RUN.rrd``); never
        ``path`` itself.
    check
        Read the copy back with :func:`load_recording` (it must be a heli2dof recording;
        if it is not, the copy is removed and the error names ``path``).

    Raises
    ------
    RecordingError
        If ``path`` is missing, ``out`` is ``path``, or rerun cannot read or write it.
    """
    path = Path(path)
    out = path.with_suffix(".repaired.rrd") if out is None else Path(out)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    if out.resolve() == path.resolve():
        raise RecordingError(f"{out}: the repaired copy must not overwrite the original")
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [rerun_executable(), "rrd", "merge", "--continue-on-error", str(path), "-o", str(out)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=600,
                              env={**os.environ, "RUST_LOG": "warn"})
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RecordingError(f"{path}: cannot run {cmd[0]} rrd merge: {exc}") from None
    if done.returncode != 0 or not out.is_file():
        tail = " | ".join(done.stderr.strip().splitlines()[-2:])
        raise RecordingError(f"{path}: rerun rrd merge failed (status {done.returncode})"
                             f"{': ' + tail if tail else ''}")
    if check:
        try:
            load_recording(out)
        except RecordingError as exc:   # a copy of another program's file helps no one
            out.unlink(missing_ok=True)
            why = str(exc).removeprefix(f"{out}: ")
            raise RecordingError(f"{path}: no repaired copy written: {why}") from None
    return out


def _decode(path: Path, store: Any, chunks: list[Any]) -> Recording:
    """The :class:`Recording` held by ``chunks`` of ``store`` (read in memory)."""
    return RecordingStream.scan(path, store, lambda: iter(chunks)).to_recording()


#: Rows per batch of a streamed export (:func:`export_recording` of a
#: :class:`RecordingStream`): about 30 MiB of float64 per batch at 60 signals.
EXPORT_ROWS = 1 << 16


def sorted_unique(steps: np.ndarray) -> np.ndarray:
    """``np.unique(steps)`` of an integer array, by a sort (the writer's chunks come sorted:
    returned as they are). numpy 2.4's ``np.unique`` hashes integers first, about 100 times
    slower here (450k steps: 0.98 s against 8.5 ms), and the step sets of a long recording
    were most of a read's time."""
    if len(steps) < 2 or bool(np.all(steps[1:] > steps[:-1])):
        return steps
    ordered = np.sort(steps)
    return ordered[np.concatenate(([True], ordered[1:] != ordered[:-1]))]


class _StepUnion:
    """The sorted union of many step arrays, merged in amortised O(N log N)."""

    def __init__(self) -> None:
        self._merged = np.zeros(0, dtype=np.int64)
        self._pending: list[np.ndarray] = []
        self._pending_n = 0

    def add(self, steps: np.ndarray) -> None:
        self._pending.append(steps)
        self._pending_n += len(steps)
        if self._pending_n > max(len(self._merged), 1 << 16):
            self._merge()

    def _merge(self) -> None:
        if self._pending:
            self._merged = sorted_unique(np.concatenate([self._merged, *self._pending]))
            self._pending, self._pending_n = [], 0

    def result(self) -> np.ndarray:
        self._merge()
        return self._merged


@dataclass
class RecordingStream(_RecordedRun):
    """A heli2dof recording as two passes over its chunks, one chunk in memory at a time.

    :meth:`scan` (the first pass) reads the metadata, the layout and the set of recorded
    steps, and checks everything :func:`load_recording` checks; :meth:`windows` (the
    second) yields the signals in batches of consecutive steps. A batch is given out once
    no chunk still to come holds one of its steps (the chunks' first steps, in file order,
    say when), so the rows a pass holds are one batch and the chunks that straddle it,
    for the writer's chunks, which come in step order; a file whose chunks do not is
    still read right, holding more.
    """

    path: Path
    application_id: str
    recording_id: str
    meta: dict[str, Any]
    outcome: dict[str, Any] | None
    layout: dict[str, tuple[str, ...]]
    steps: np.ndarray
    display: dict[str, Any]
    chunk_lows: np.ndarray      # per data chunk in file order: its first step
    chunks: Callable[[], Iterator[Any]]
    unfinished: bool = False
    #: file entity -> the series its rows hold before the display ones (schema.stored_layout;
    #: a /2 file: the layout itself)
    stored: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: k_a [pitch, yaw] the derived series are rebuilt with (None: a /2 file stores them)
    k_a: tuple[float, float] | None = None

    @classmethod
    def scan(cls, path: Path, store: Any, chunks: Callable[[], Iterator[Any]]
             ) -> RecordingStream:
        """The first pass over ``chunks()``: statics, layout, steps; RecordingError for a
        file that is not a heli2dof recording of :data:`SCHEMA`."""
        statics: dict[str, Any] = {}
        union = _StepUnion()
        lows: list[tuple[str, int]] = []
        widths: list[tuple[str, int]] = []
        # steps of chunks of entities not (yet) known to hold signals: the viewer's display
        # entities of a /4 file (every tenth step) are no signals, and make no step
        deferred: list[tuple[str, np.ndarray]] = []
        for chunk in chunks():
            rb = chunk.to_record_batch()
            if chunk.is_static:
                _read_static(path, chunk.entity_path, rb, statics)
                continue
            names = rb.schema.names
            if _SCALARS not in names or STEP not in names:
                continue
            steps = rb.column(STEP).to_numpy(zero_copy_only=False).astype(np.int64)
            known = statics.get("stored") or statics.get("layout") or {}
            if chunk.entity_path in known:
                union.add(sorted_unique(steps))
            else:
                deferred.append((chunk.entity_path, sorted_unique(steps)))
            lows.append((chunk.entity_path,
                         int(steps.min()) if len(steps) else np.iinfo(np.int64).max))
            widths.append((chunk.entity_path,
                           _scalar_width(_scalar_column(rb, path, chunk.entity_path))))
        if statics.get("meta") is None:
            raise RecordingError(f"{path}: no heli2dof metadata at {META_RUN}")
        _check_schema(path, statics.get("schema"), META_RUN)
        layout_raw = statics.get("layout")
        if layout_raw is None and lows:
            raise RecordingError(f"{path}: signals but no entity layout at {META_LAYOUT}")
        layout: dict[str, tuple[str, ...]] = {}
        for entity, keys in (layout_raw or {}).items():
            if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
                raise RecordingError(f"{path}: {META_LAYOUT} entry {entity!r} is not a key "
                                     "list")
            layout[entity] = tuple(keys)
        display = statics.get("display") or {}
        stored, k_a = _stored(path, statics, layout)
        for entity, steps in deferred:
            if entity in stored:
                union.add(steps)
        for entity, width in widths:
            if entity in stored:
                _signal_width(path, entity, width, stored[entity], display)
        return cls(path=path, application_id=store.application_id,
                   recording_id=store.recording_id, meta=statics["meta"],
                   outcome=statics.get("outcome"), layout=layout, steps=union.result(),
                   display=display,
                   chunk_lows=np.array([low for e, low in lows if e in stored], dtype=np.int64),
                   chunks=chunks, stored=stored, k_a=k_a)

    @property
    def _time_entity(self) -> str:
        """The file entity that holds ``/loop`` (its host in a ``/3`` file)."""
        for entity, keys in self.stored.items():
            if entity == _TIME_ENTITY or any(signal_of(entity, k).startswith(_TIME_ENTITY + ":")
                                             for k in keys):
                return entity
        return _TIME_ENTITY

    def windows(self, rows: int | None = None
                ) -> Iterator[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]]:
        """The second pass: ``(steps, time_s, signals)`` batches of at least ``rows`` steps
        (the last one shorter; None: one batch of the whole run), in step order. The
        signals are as :attr:`Recording.signals`; together the batches are exactly what
        :func:`load_recording` returns."""
        # the first step of the chunks still to come, after each data chunk
        still_to_come = np.append(np.minimum.accumulate(self.chunk_lows[::-1])[::-1],
                                  np.iinfo(np.int64).max)[1:]
        pending: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        time_entity = self._time_entity
        done = 0         # steps given out
        i = 0            # data chunks read
        for chunk in self.chunks():
            if chunk.is_static:
                continue
            entity = chunk.entity_path
            rb = chunk.to_record_batch()
            data = _data_rows(rb, self.path, entity)
            if data is None:
                continue
            if entity not in self.stored:   # no signals: the viewer's display entities
                continue
            steps, rows_ = data
            rows_ = _signal_rows(self.path, entity, rows_, self.stored[entity], self.display)
            pending.setdefault(entity, []).append((steps, rows_))
            if TIME in rb.schema.names and entity == time_entity:
                ns = rb.column(TIME).cast(pa.int64()).to_numpy(zero_copy_only=False)
                pending.setdefault(_TIME_KEY, []).append((steps, ns[:, None]))
            ready = int(np.searchsorted(self.steps, still_to_come[i], side="left"))
            i += 1
            if rows is not None and ready - done >= rows:
                yield self._batch(pending, done, ready)
                done = ready
        if done < self.n or done == 0:
            yield self._batch(pending, done, self.n)

    def _batch(self, pending: dict[str, list[tuple[np.ndarray, np.ndarray]]], start: int,
               stop: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Steps ``start:stop`` of the run, taken out of ``pending``."""
        steps = self.steps[start:stop]
        bound = self.steps[stop] if stop < self.n else np.iinfo(np.int64).max
        held: dict[str, np.ndarray] = {}
        for entity, keys in self.stored.items():
            block = _take(pending.get(entity), steps, bound, len(keys), np.nan, np.float64)
            for j, key in enumerate(keys):
                held[signal_of(entity, key)] = np.ascontiguousarray(block[:, j])
        if self.k_a is not None:
            held.update(_derived(held, self.layout, self.k_a, len(steps)))
        nan = None
        signals: dict[str, np.ndarray] = {}
        for entity, keys in self.layout.items():   # layout order; NaN where not held
            for key in keys:
                name = column_name(entity, key)
                values = held.get(name)
                if values is None:
                    nan = np.full(len(steps), np.nan) if nan is None else nan
                    values = nan.copy()
                signals[name] = values
        time_ns = _take(pending.get(_TIME_KEY), steps, bound, 1, -1, np.int64)[:, 0]
        time_s = time_ns.astype(float) * 1e-9
        time_s[time_ns < 0] = np.nan
        return steps, time_s, signals

    def to_recording(self) -> Recording:
        """The whole recording in memory."""
        parts = list(self.windows())
        steps, time_s, signals = parts[0] if len(parts) == 1 else (
            np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            {name: np.concatenate([p[2][name] for p in parts]) for name in parts[0][2]})
        return Recording(path=self.path, application_id=self.application_id,
                         recording_id=self.recording_id, meta=self.meta,
                         outcome=self.outcome, steps=steps, time_s=time_s,
                         layout=self.layout, signals=signals, unfinished=self.unfinished)


#: The key of ``/loop``'s time rows among the pending rows of :meth:`RecordingStream.windows`.
_TIME_KEY = "\0time"


def _stored(path: Path, statics: dict[str, Any], layout: dict[str, tuple[str, ...]]
            ) -> tuple[dict[str, tuple[str, ...]], tuple[float, float] | None]:
    """(file entity -> its stored series, k_a of the derived series) of a file: a /3 file's
    ``stored_json`` and ``derived_json``; a /2 file stores every SI series (its layout, no
    derived series)."""
    if statics.get("schema") == SCHEMA_2 or "stored" not in statics:
        if statics.get("schema") != SCHEMA_2 and layout:
            raise RecordingError(f"{path}: {META_LAYOUT} has no stored_json ({SCHEMA})")
        return dict(layout), None
    stored = {}
    for entity, keys in statics["stored"].items():
        if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
            raise RecordingError(f"{path}: {META_LAYOUT} stored entry {entity!r} is not a key "
                                 "list")
        stored[entity] = tuple(keys)
    try:
        k_a = tuple(float(v) for v in statics["derived"]["k_a"])
        if len(k_a) != len(AXES):
            raise ValueError(f"{len(k_a)} values")
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: {META_LAYOUT} derived_json holds no k_a pair: "
                             f"{exc}") from None
    return stored, k_a  # type: ignore[return-value]


def _derived(held: dict[str, np.ndarray], layout: dict[str, tuple[str, ...]],
             k_a: tuple[float, float], n: int) -> dict[str, np.ndarray]:
    """The :data:`~twin.recording.schema.DERIVED` series of ``layout`` not in ``held``,
    computed as the writer of a ``/2`` file computed them (the same float64 operations:
    the same values bit for bit): bounds y_d +- k_a, z1 = measured - y_d, +-k_a."""
    out: dict[str, np.ndarray] = {}
    nan = np.full(n, np.nan)
    for i, ax in enumerate(AXES):
        y_d = held.get(f"/tracking/{ax}:y_d", nan)
        measured = held.get(f"/tracking/{ax}:measured", nan)
        for family, keys in DERIVED.items():
            entity = f"{family}/{ax}"
            for key in keys:
                name = column_name(entity, key)
                if key in layout.get(entity, ()) and name not in held:
                    out[name] = _derive_one(family, key, y_d, measured, k_a[i])
    return out


def _derive_one(family: str, key: str, y_d: np.ndarray, measured: np.ndarray,
                k_a: float) -> np.ndarray:
    """One derived series of an axis (see :func:`_derived`)."""
    if family == "/error" and key == "z1":
        return measured - y_d
    if family == "/error":
        return np.full(len(y_d), k_a if key == "upper" else -k_a)
    return y_d + k_a if key == "upper" else y_d - k_a


def _read_static(path: Path, entity: str, rb: pa.RecordBatch, statics: dict[str, Any]) -> None:
    """Keep what a static chunk says about the run: metadata, layout, outcome."""
    names = rb.schema.names
    if entity == META_RUN and "run_json" in names:
        statics["meta"] = _static_json(rb, "run_json", path, entity)
        statics["schema"] = _static_text(rb, "schema")
    elif entity == META_LAYOUT and "layout_json" in names:
        statics["layout"] = _static_json(rb, "layout_json", path, entity)
        if "display_json" in names:   # the viewer's series after the SI ones
            statics["display"] = _static_json(rb, "display_json", path, entity)
        if "stored_json" in names:    # /3: the series the rows hold, and the derived ones'
            statics["stored"] = _static_json(rb, "stored_json", path, entity)
            statics["derived"] = (_static_json(rb, "derived_json", path, entity)
                                  if "derived_json" in names else {})
        _check_schema(path, _static_text(rb, "schema"), META_LAYOUT)
    elif entity == META_OUTCOME and "outcome_json" in names:
        statics["outcome"] = _static_json(rb, "outcome_json", path, entity)


def _data_rows(rb: pa.RecordBatch, path: Path, entity: str
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """(steps, (n, w) values) of a chunk of scalars on the step timeline, else None."""
    names = rb.schema.names
    if _SCALARS not in names or STEP not in names:
        return None
    steps = rb.column(STEP).to_numpy(zero_copy_only=False).astype(np.int64)
    return steps, _scalar_rows(rb, path, entity)


def _signal_width(path: Path, entity: str, width: int, keys: tuple[str, ...],
                  display: dict[str, Any]) -> int:
    """How many of a chunk's ``width`` series are signals (the viewer's display series,
    after them, are not); RecordingError if it has more than its layout names."""
    shown = len(display.get(entity) or ())
    if shown and width == len(keys) + shown:
        width = len(keys)
    if width > len(keys):
        raise RecordingError(f"{path}: {entity} has {width} series, its layout names "
                             f"{len(keys)}")
    return width


def _signal_rows(path: Path, entity: str, rows: np.ndarray, keys: tuple[str, ...],
                 display: dict[str, Any]) -> np.ndarray:
    """A chunk's rows without the display series."""
    width = _signal_width(path, entity, rows.shape[1], keys, display)
    return rows if width == rows.shape[1] else rows[:, :width]


def _take(pieces: list[tuple[np.ndarray, np.ndarray]] | None, steps: np.ndarray, bound: Any,
          width: int, fill: float, dtype: Any) -> np.ndarray:
    """(len(steps), width) block of the ``pieces`` rows at ``steps`` (every step below
    ``bound``), in file order (a later row of a step wins), ``fill`` elsewhere; the rows
    taken leave ``pieces``."""
    block = np.full((len(steps), width), fill, dtype=dtype)
    if not pieces:
        return block
    kept = []
    for piece_steps, rows in pieces:
        now = piece_steps < bound
        if now.all():
            block[np.searchsorted(steps, piece_steps), : rows.shape[1]] = rows
            continue
        if now.any():
            block[np.searchsorted(steps, piece_steps[now]), : rows.shape[1]] = rows[now]
        kept.append((piece_steps[~now], rows[~now]))
    pieces[:] = kept
    return block


# ---------------------------------------------------------------------- export
def export_table(recording: Recording) -> pa.Table:
    """All scalar signals as an Arrow table: ``step``, ``time_s``, then one float64 column
    per signal, named ``<entity path>:<series key>`` (``/input/pitch:tau``), in layout order
    (the order of ``docs/recording.md``)."""
    return pa.table(_export_columns(recording.steps, recording.time_s, recording.signals))


def _export_columns(steps: np.ndarray, time_s: np.ndarray, signals: dict[str, np.ndarray]
                    ) -> dict[str, pa.Array]:
    cols = {"step": pa.array(steps, type=pa.int64()),
            "time_s": pa.array(time_s, type=pa.float64())}
    for name, values in signals.items():
        cols[name] = pa.array(values, type=pa.float64())
    return cols


#: Rows per Parquet row group: pyarrow's ``write_table`` default, so that a streamed
#: export is the same file as one written from the whole table.
_ROW_GROUP = 1024 * 1024


def export_recording(recording: Recording | RecordingStream, out: str | Path) -> Path:
    """Write :func:`export_table` to ``out`` (``.csv`` or ``.parquet``).

    Floats are written with enough digits to round-trip float64 exactly. A recording
    opened with :func:`stream_recording` is written :data:`EXPORT_ROWS` steps at a time
    (Parquet: one row group of 1 Mi rows at a time, as ``pyarrow.parquet.write_table``
    groups them), the same bytes as from the whole table. The file is written as a
    temporary one beside ``out`` (``.STEM.part.SUFFIX``) and renamed to ``out`` when whole: an
    error or Ctrl-C removes the temporary file and leaves an earlier ``out`` as it was.

    Raises
    ------
    ValueError
        Unknown suffix.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise ValueError(f"export format must be .csv or .parquet, got {out.name!r}")
    with written_whole(out) as part:
        if isinstance(recording, Recording):
            _write_table(export_table(recording), part)
        elif suffix == ".parquet":
            _stream_parquet(recording, part)
        else:
            _stream_csv(recording, part)
    return out


@contextmanager
def written_whole(out: str | Path) -> Iterator[Path]:
    """The temporary path to write ``out`` at, renamed to ``out`` when the block ends.

    The temporary file is ``.STEM.part.SUFFIX`` beside ``out`` (beside a symlink's target:
    the target is replaced, not the link), so the rename is atomic. An error or Ctrl-C in
    the block removes only the temporary file: an earlier ``out`` is left as it was.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    target = out.resolve()
    part = target.with_name(f".{target.stem}.part{target.suffix}")   # its format's suffix
    try:
        yield part
        os.replace(part, target)   # whole: an earlier file there is replaced only now
    except BaseException:          # Ctrl-C included: no half-written file is left behind
        part.unlink(missing_ok=True)
        raise


def _write_table(table: pa.Table, out: Path) -> None:
    if out.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, out)
    else:
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, out)


def _stream_csv(stream: RecordingStream, out: Path) -> None:
    """The export table's rows, :data:`EXPORT_ROWS` steps at a time."""
    import pyarrow.csv as pcsv

    writer = None
    try:
        for batch in stream.windows(EXPORT_ROWS):
            table = pa.table(_export_columns(*batch))
            if writer is None:
                writer = pcsv.CSVWriter(out, table.schema)
            writer.write_table(table)
    finally:
        if writer is not None:
            writer.close()


def _stream_parquet(stream: RecordingStream, out: Path) -> None:
    """The export table in row groups of :data:`_ROW_GROUP` rows, as
    ``pyarrow.parquet.write_table`` groups them, each filled in place from the batches
    and written whole (a row group cut into chunks may encode otherwise)."""
    import pyarrow.parquet as pq

    names = ["step", "time_s", *stream.signal_names]
    schema = pa.schema([("step", pa.int64())]
                       + [(name, pa.float64()) for name in names[1:]])
    size = min(_ROW_GROUP, stream.n)
    steps = np.empty(size, dtype=np.int64)
    values = np.empty((len(names) - 1, size))
    group_start, filled = 0, 0

    def write_group(writer: Any, rows: int) -> None:
        writer.write_table(pa.table([pa.array(steps[:rows], type=pa.int64())]
                                    + [pa.array(v[:rows], type=pa.float64()) for v in values],
                                    schema=schema))

    with pq.ParquetWriter(out, schema) as writer:
        for batch_steps, time_s, signals in stream.windows(EXPORT_ROWS):
            columns = [time_s, *(signals[name] for name in names[2:])]
            taken = 0
            while taken < len(batch_steps):
                group = min(_ROW_GROUP, stream.n - group_start)
                k = min(group - filled, len(batch_steps) - taken)
                steps[filled:filled + k] = batch_steps[taken:taken + k]
                for row, column in zip(values, columns, strict=True):
                    row[filled:filled + k] = column[taken:taken + k]
                filled, taken = filled + k, taken + k
                if filled == group:
                    write_group(writer, group)
                    group_start, filled = group_start + group, 0
        if stream.n == 0:
            write_group(writer, 0)


# ---------------------------------------------------------------------- resim
@dataclass
class ResimResult:
    """Re-simulation of a recording's commands on the twin.

    Attributes
    ----------
    steps
        (N,) step indices compared.
    recorded, resimulated
        (N, 4) states [theta, psi, theta_dot, psi_dot] (true state where the recording has
        it, else the measurement), rad and rad/s.
    resimulated_measured
        (N, 4) what the twin's sensors read during the re-simulation (its encoders).
    u_applied
        (N, 2) the recorded commands that drove the twin, V.
    tau_recorded, tau_resimulated
        (N, 2) applied voltages, V.
    rms_divergence_rad, max_divergence_rad
        Per axis [pitch, yaw] of ``resimulated - recorded`` angles, rad.
    compared_to
        ``"true"`` or ``"measured"``: which recorded state was the reference.
    params
        Name of the parameter set that was simulated.
    """

    steps: np.ndarray
    recorded: np.ndarray
    resimulated: np.ndarray
    tau_recorded: np.ndarray
    tau_resimulated: np.ndarray
    rms_divergence_rad: np.ndarray
    max_divergence_rad: np.ndarray
    compared_to: str
    params: str
    resimulated_measured: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    plant: HeliParams | None = None
    backlash: bool = True

    def summary(self) -> dict[str, Any]:
        """The ``--summary`` JSON body."""
        d = self.resimulated[:, :2] - self.recorded[:, :2]
        rate = self.resimulated[:, 2:] - self.recorded[:, 2:]
        tau = self.tau_resimulated - self.tau_recorded
        finite_tau = np.all(np.isfinite(tau), axis=1)
        return {
            "steps": int(len(self.steps)),
            "params": self.params,
            "compared_to": self.compared_to,
            "rms_divergence_rad": self.rms_divergence_rad.tolist(),
            "max_divergence_rad": self.max_divergence_rad.tolist(),
            "final_divergence_rad": (d[-1] if len(d) else np.zeros(2)).tolist(),
            "max_rate_divergence_rad_s": (np.max(np.abs(rate), axis=0) if len(rate)
                                          else np.zeros(2)).tolist(),
            "max_tau_divergence_v": (np.max(np.abs(tau[finite_tau]), axis=0)
                                     if finite_tau.any() else np.zeros(2)).tolist(),
        }


def resimulate(recording: Recording, params: HeliParams | str | Path | None = None,
               *, backlash: bool | None = None) -> ResimResult:
    """Drive a fresh twin with the recorded commands from the recorded initial state.

    The command applied in step k is the recorded ``u_sent`` (what the HAL sent after its
    safety layer; ``u_d`` where that is missing). The twin starts from the recorded state
    of step 0 with the gear at rest (tau = 0), as :class:`~twin.hal.sim.SimRig` does.

    Parameters
    ----------
    recording
        From :func:`load_recording`.
    params
        Plant parameters to simulate (default: the recorded plant).
    backlash
        Gear slack on/off (default: as recorded).

    Raises
    ------
    RecordingError
        If the recording has no steps or no commands.
    """
    from twin.plant.params import resolve_params
    from twin.plant.twin import Twin

    if recording.n < 1:
        raise RecordingError(f"{recording.path}: the recording holds no steps")
    plant = recording.plant() if params is None else resolve_params(params)
    if backlash is None:
        backlash = bool(recording.meta.get("backlash", True))
    true = recording.state("true")
    use_true = bool(np.all(np.isfinite(true[0])))
    recorded = true if use_true else recording.state("measured")
    u = recording.pair("/input/{ax}:u_sent")
    u_d = recording.pair("/input/{ax}:u_d")
    u = np.where(np.isfinite(u), u, u_d)
    if not np.all(np.isfinite(recorded[0])):
        raise RecordingError(f"{recording.path}: no initial state at step 0")
    twin = Twin(plant, backlash=backlash, control_period=recording.meta.get("control_period_s"),
                lock=recording.meta.get("lock"))   # an identification run's clamped axis
    twin.reset(*recorded[0])
    n = recording.n
    sim = np.full((n, 4), np.nan)
    meas = np.full((n, 4), np.nan)
    tau = np.full((n, 2), np.nan)
    sim[0], meas[0] = twin.state, twin.measured
    for k in range(n):
        if not np.all(np.isfinite(u[k])):
            log.warning("resim stops at step %d: no recorded command", k)
            break
        twin.step(u[k])
        tau[k] = twin.tau
        if k + 1 < n:
            sim[k + 1], meas[k + 1] = twin.state, twin.measured
    ok = np.all(np.isfinite(sim[:, :2]) & np.isfinite(recorded[:, :2]), axis=1)
    d = (sim[:, :2] - recorded[:, :2])[ok]
    rms = np.sqrt(np.mean(d**2, axis=0)) if len(d) else np.zeros(2)
    mx = np.max(np.abs(d), axis=0) if len(d) else np.zeros(2)
    return ResimResult(steps=recording.steps, recorded=recorded, resimulated=sim,
                       tau_recorded=recording.pair("/input/{ax}:tau"), tau_resimulated=tau,
                       rms_divergence_rad=rms, max_divergence_rad=mx,
                       compared_to="true" if use_true else "measured", params=plant.name,
                       resimulated_measured=meas, u_applied=u, plant=plant,
                       backlash=backlash)


#: Comparison entities of a re-simulation recording (series keys): angle and rate per
#: axis, recorded against re-simulated, and the angle divergence of both axes. They sit
#: beside the standard entities (:func:`~twin.recording.recorder.entity_layout`) that
#: make the file a heli2dof recording of its own.
RESIM_LAYOUT: dict[str, tuple[str, ...]] = {
    **{f"/resim/tracking/{ax}": ("recorded", "resim") for ax in AXES},
    **{f"/resim/rate/{ax}": ("recorded", "resim") for ax in AXES},
    "/resim/divergence": AXES,
}


def _resim_blueprint() -> rrb.Blueprint:
    def view(name: str, path: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin="/", contents=[path])

    views = [view(f"{ax}: recorded vs resim [rad]", f"/resim/tracking/{ax}") for ax in AXES]
    views += [view("divergence resim - recorded [rad]", "/resim/divergence"),
              view("resim tau [V]", "/input/**")]
    return rrb.Blueprint(rrb.Grid(*views, grid_columns=2), rrb.TimePanel(timeline=TIME))


def resim_recording_id(recording_id: str) -> str:
    """The recording id of the re-simulation of ``recording_id`` (a fixed derivation, so
    re-running ``--resim`` replaces rather than adds)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"heli2dof:resim:{recording_id}"))


def _resim_runlog(recording: Recording, result: ResimResult) -> Any:
    """The re-simulated run as a :class:`~twin.run.runlog.RunLog`: the twin's states and
    tau, the recorded time, references and commands."""
    from twin.run.runlog import RunLog

    n = recording.n
    lg = RunLog(n + 1)
    lg.t[:n] = recording.signal("/loop:t")
    lg.seq[:n] = np.arange(n)
    lg.state_true[:n] = result.resimulated
    lg.state_measured[:n] = (result.resimulated if result.resimulated_measured is None
                             else result.resimulated_measured)
    lg.y_d[:n] = recording.pair("/tracking/{ax}:y_d")
    lg.yd_dot[:n] = recording.pair("/rate/{ax}:y_d")
    lg.yd_ddot[:n] = recording.pair("/reference/accel:{ax}")
    lg.u_d[:n] = recording.pair("/input/{ax}:u_d")
    lg.u_sent[:n] = (recording.pair("/input/{ax}:u_sent") if result.u_applied is None
                     else result.u_applied)
    lg.tau[:n] = result.tau_resimulated
    lg.n = n
    return lg


def write_resim_recording(recording: Recording, result: ResimResult, out: str | Path) -> Path:
    """Write the re-simulation as a heli2dof recording that replay, export and resim read.

    The file holds the re-simulated run in the standard layout (the twin's state and tau,
    the recorded references and commands; metadata with the plant that was simulated and
    ``resim_of`` naming the source), written by the same
    :class:`~twin.recording.recorder.Recorder` as a live run, plus the comparison
    entities :data:`RESIM_LAYOUT` and ``/resim/summary``. Its recording id is
    :func:`resim_recording_id` of the source's: the viewer shows the two side by side
    (``rerun RUN.rrd RUN.resim.rrd``), and its default blueprint overlays recorded and
    re-simulated angles. It is written beside ``out`` (``.STEM.part.rrd``) and renamed to
    ``out`` when whole: an error or Ctrl-C leaves an earlier ``out`` as it was.
    """
    out = Path(out)
    with written_whole(out) as part:
        _write_resim(recording, result, part, out)
    return out


def _write_resim(recording: Recording, result: ResimResult, out: Path, name: Path) -> None:
    """:func:`write_resim_recording`'s file ``name``, written to ``out``."""
    from twin.recording.recorder import Recorder
    from twin.run.loop import RunResult

    rec = rr.RecordingStream(APP_ID, recording_id=resim_recording_id(recording.recording_id))
    try:
        rec.save(out, default_blueprint=_resim_blueprint())
    except (RuntimeError, OSError) as exc:   # rerun raises RuntimeError for a bad path
        raise RecordingError(f"{name}: cannot write the re-simulation recording: {exc}"
                             ) from None
    runlog = _resim_runlog(recording, result)
    period = float(recording.meta.get("control_period_s") or np.nan)
    meta = {**recording.meta, "resim_of": {"path": str(recording.path),
                                           "recording_id": recording.recording_id},
            "rig": f"resim of {recording.path.name}", "backlash": result.backlash}
    if result.plant is not None:
        meta["plant"] = result.plant.to_dict()
    applied = int(np.count_nonzero(np.all(np.isfinite(result.tau_resimulated), axis=1)))
    sink = Recorder(rec, model_params=result.plant, backlash=result.backlash)
    sink.start(meta, runlog)
    sink.update(runlog.n)
    rs, rd = result.resimulated, result.recorded
    blocks: dict[str, np.ndarray] = {}
    for i, ax in enumerate(AXES):
        blocks[f"/resim/tracking/{ax}"] = np.column_stack([rd[:, i], rs[:, i]])
        blocks[f"/resim/rate/{ax}"] = np.column_stack([rd[:, 2 + i], rs[:, 2 + i]])
    blocks["/resim/divergence"] = rs[:, :2] - rd[:, :2]
    for path, keys in RESIM_LAYOUT.items():
        rec.log(path, rr.SeriesLines(names=[f"{path.rsplit('/', 1)[-1]} {k}" for k in keys]),
                static=True)
    rec.log("/resim/layout", rr.AnyValues(layout_json=json.dumps(RESIM_LAYOUT)), static=True)
    rec.log("/resim/summary", rr.AnyValues(summary_json=json.dumps(result.summary())),
            static=True)
    times = np.nan_to_num(recording.time_s, nan=0.0)
    rec.send_record_batch(scalar_batch(recording.steps, times, blocks), index=[STEP, TIME])
    complete = applied == recording.n
    sink.finish(RunResult(log=runlog, steps=runlog.n, stopped_early=not complete,
                          stop_reason="completed" if complete else
                          f"no recorded command after step {applied}",
                          wall_s=0.0, period=period, meta=meta))


# ---------------------------------------------------------------------- recontrol
@dataclass
class RecontrolResult:
    """A controller run over recorded states (open loop: its commands are not applied).

    Attributes
    ----------
    controller
        Name of the controller that was run.
    u_recorded, u_new
        (N, 2) recorded and new commands u_d, V (NaN after a stop).
    steps_run
        Steps computed before the end or a stop.
    stop_reason
        ``completed`` or the error that stopped the controller (e.g. a breach).
    """

    controller: str
    u_recorded: np.ndarray
    u_new: np.ndarray
    steps_run: int
    stop_reason: str

    def summary(self) -> dict[str, Any]:
        """RMS and max command difference per axis [pitch, yaw], V."""
        d = (self.u_new - self.u_recorded)[: self.steps_run]
        d = d[np.all(np.isfinite(d), axis=1)]
        z = np.zeros(2)
        return {"controller": self.controller, "steps_run": self.steps_run,
                "stop_reason": self.stop_reason,
                "rms_command_difference_v": (np.sqrt(np.mean(d**2, axis=0)) if len(d)
                                             else z).tolist(),
                "max_command_difference_v": (np.max(np.abs(d), axis=0) if len(d)
                                             else z).tolist()}


def _settings_for(name: str, recording: Recording) -> dict[str, Any]:
    """Gain keywords of law ``name`` for a recording, through the controller registry.

    The recorded law gets its recorded gains (the entry's ``restore``); another law gets
    its default gain set for the recorded nominal parameters.

    Raises
    ------
    RecordingError
        Recorded gains that the law's gains dataclass rejects.
    """
    from controllers import GainError, controller_entry
    from controllers.registry import same_law

    entry = controller_entry(name)
    if not same_law(entry, recording.meta):
        return entry.gain_set(None, str((recording.meta.get("nominal") or {}).get("name")))[1]
    try:
        return entry.restore(entry, recording.meta)
    except GainError as exc:
        raise RecordingError(f"{recording.path}: {exc}") from None


def recontrol(recording: Recording, name: str, *, nominal: HeliParams | None = None,
              seed: int | None = None) -> RecontrolResult:
    """Run controller ``name`` over the recorded measured states and references.

    The controller sees exactly what the recorded one saw (time, measured state, y_d and
    its derivatives) step by step; its commands are compared with the recorded ``u_d``.
    Run on the recorded law with the recorded settings and seed it reproduces the
    recorded commands.

    Parameters
    ----------
    recording
        From :func:`load_recording`.
    name
        A registry name (``controllers.CONTROLLER_NAMES``), an import path
        ``package.module:Class`` or an installed plugin's entry point (a plugin law the
        recording ran gets its recorded gains back).
    nominal
        The controller's model (default: the recorded nominal parameters).
    seed
        Seed of the controller's generator (default: the recorded seed).
    """
    from controllers import ControllerError, Reference, controller_entry

    nominal = recording.nominal() if nominal is None else nominal
    seed = recording.meta.get("seed") if seed is None else seed
    gains = _settings_for(name, recording)
    dt = float(recording.meta.get("control_period_s") or nominal.control_period)
    controller = controller_entry(name).build(nominal.model(), dt,
                                              rng=np.random.default_rng(seed), **gains)
    controller.reset()
    x = recording.state("measured")
    y, yd = recording.pair("/tracking/{ax}:y_d"), recording.pair("/rate/{ax}:y_d")
    ydd = recording.pair("/reference/accel:{ax}")
    t = recording.signal("/loop:t")
    u_rec = recording.pair("/input/{ax}:u_d")
    u_new = np.full_like(u_rec, np.nan)
    stop = "completed"
    k = 0
    for k in range(recording.n):
        try:
            out = controller.compute(float(t[k]), x[k], Reference(y[k], yd[k], ydd[k]))
        except (ControllerError, ValueError) as exc:
            stop = f"{type(exc).__name__}: {exc}"
            break
        u_new[k] = out.u_d
    else:
        k = recording.n
    return RecontrolResult(controller=name, u_recorded=u_rec, u_new=u_new, steps_run=k,
                           stop_reason=stop)
