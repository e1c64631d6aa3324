"""rerun recorder of a closed-loop run: every signal, a 3D rig and a default blueprint.

:class:`Recorder` is a :class:`~twin.loop.StepSink`. The control loop only tells it how
many rows of the preallocated :class:`~twin.runlog.RunLog` are final (an integer store
per step); a background thread turns finished rows into columns and sends them with
``RecordingStream.send_columns`` in chunks, so that no per-step ``rr.log`` runs on the
control thread (design.md section 8: ``rr.log`` costs about 32 us a call).

Every signal is one float64 scalar series on two timelines, ``time`` (run time, a
duration) and ``step`` (control-step index); the entity paths are listed in
:data:`SIGNAL_PATHS_DOC` and in ``docs/recording.md``. Static metadata (plant and nominal
parameters, controller and gains, reference, seed, version, git commit, k_a, backlash,
rig URI) is stored as JSON under ``/meta/run`` so that replay can rebuild the plant.

Nothing is lost on a stop: :meth:`Recorder.finish` runs on every stop path of
:func:`~twin.loop.run_closed_loop` (breach, exception, Ctrl-C); it sends the remaining rows,
writes ``/meta/outcome`` and closes the file, which ``rerun rrd verify`` then accepts.
"""

from __future__ import annotations

import json
import logging
import threading
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from twin.rig_geometry import RIG_ROOT, RigGeometry, log_rig_static, rig_columns, rig_geometry

if TYPE_CHECKING:
    from twin.loop import RunResult
    from twin.params import HeliParams
    from twin.runlog import RunLog

__all__ = ["APP_ID", "SCHEMA", "TIME", "STEP", "AXES", "STATE_NAMES", "Recorder",
           "RecordingError", "recorder_for_cli", "default_blueprint", "signal_columns",
           "META_RUN", "META_OUTCOME", "scalar_batch"]

log = logging.getLogger(__name__)

#: rerun application id of every heli2dof recording.
APP_ID = "heli2dof"
#: Version tag of the entity layout, stored next to the metadata.
SCHEMA = "heli2dof.recording/1"
#: Timeline names: run time (duration, s) and control-step index (sequence).
TIME, STEP = "time", "step"
#: Axis names in state/summary order [pitch, yaw].
AXES = ("pitch", "yaw")
#: Names of the four state components [theta, psi, theta_dot, psi_dot].
STATE_NAMES = ("pitch", "yaw", "pitch_rate", "yaw_rate")
#: Entity paths of the static metadata (JSON strings).
META_RUN, META_OUTCOME, META_TEXT = "/meta/run", "/meta/outcome", "/meta/description"
#: Largest chunk, rows (10 s at 1 kHz), and the background flush period, s. The sender
#: wakes every period and sends whatever is final: a real-time 1 kHz run gives chunks of
#: about 250 rows (live view lags by about that much), a faster-than-real-time sim larger
#: ones; each chunk has a fixed cost of a few ms, so fewer, larger chunks are cheaper.
CHUNK_ROWS = 10_000
FLUSH_INTERVAL_S = 0.25
#: Thrust-arrow length at the voltage limit (or at 100 V where there is none), m.
ARROW_LENGTH_M = 0.25
_UNLIMITED_ARROW_V = 100.0


class RecordingError(RuntimeError):
    """A recording cannot be written or read (missing, corrupt, truncated, foreign)."""


def signal_columns(runlog: RunLog, lo: int, hi: int, k_a: np.ndarray) -> dict[str, np.ndarray]:
    """The scalar series of rows ``[lo, hi)`` keyed by entity path.

    Parameters
    ----------
    runlog
        The run's buffers.
    lo, hi
        Row range (0-based, ``hi`` exclusive).
    k_a
        Output-error bound [pitch, yaw], rad (drawn as bounds around the reference and
        around zero error).

    Returns
    -------
    dict
        Entity path -> float64 array of length ``hi - lo`` (see ``docs/recording.md``).
    """
    s = slice(lo, hi)
    n = hi - lo
    out: dict[str, np.ndarray] = {}
    def rows(arr: np.ndarray) -> np.ndarray:  # (n, k) block -> k contiguous (n,) rows
        return np.ascontiguousarray(arr[s].reshape(n, -1).T)

    for kind, arr in (("true", runlog.state_true), ("measured", runlog.state_measured)):
        for name, values in zip(STATE_NAMES, rows(arr), strict=True):
            out[f"/state/{kind}/{name}"] = values
    measured = rows(runlog.state_measured)
    y_d, yd_dot, yd_ddot = rows(runlog.y_d), rows(runlog.yd_dot), rows(runlog.yd_ddot)
    u_d, u_sent, tau = rows(runlog.u_d), rows(runlog.u_sent), rows(runlog.tau)
    z2 = runlog.diagnostics.get("z2")
    z2 = rows(z2) if z2 is not None and z2.ndim == 2 and z2.shape[1] == 2 else None
    for i, ax in enumerate(AXES):
        out[f"/reference/{ax}"] = y_d[i]
        out[f"/reference/{ax}_rate"] = yd_dot[i]
        out[f"/reference/{ax}_accel"] = yd_ddot[i]
        out[f"/bounds/{ax}/upper"] = y_d[i] + k_a[i]
        out[f"/bounds/{ax}/lower"] = y_d[i] - k_a[i]
        out[f"/error/{ax}/z1"] = measured[i] - y_d[i]
        if z2 is not None:
            out[f"/error/{ax}/z2"] = z2[i]
        out[f"/error/{ax}/upper"] = np.full(n, k_a[i])
        out[f"/error/{ax}/lower"] = np.full(n, -k_a[i])
        out[f"/input/{ax}/u_d"] = u_d[i]
        out[f"/input/{ax}/u_sent"] = u_sent[i]
        out[f"/input/{ax}/tau"] = tau[i]
    for name, arr in runlog.diagnostics.copy().items():
        part = rows(arr).T
        if part.shape[1] == 1:
            out[f"/controller/{name}"] = part[:, 0]
        else:
            labels = AXES if part.shape[1] == 2 else [str(j) for j in range(part.shape[1])]
            for j, label in enumerate(labels):
                out[f"/controller/{name}/{label}"] = part[:, j]
    for name, arr in runlog.flags.copy().items():
        out[f"/flags/{name}"] = arr[s].astype(np.float64)
    out["/timing/compute_s"] = runlog.compute_s[s]
    out["/timing/period_s"] = runlog.period_s[s]
    out["/loop/t"] = runlog.t[s]
    out["/loop/seq"] = runlog.seq[s].astype(np.float64)
    return {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in out.items()}


_SCALAR_FIELD_META = {b"rerun:kind": b"data", b"rerun:component": b"Scalars:scalars",
                      b"rerun:archetype": b"rerun.archetypes.Scalars",
                      b"rerun:component_type": b"rerun.components.Scalar"}


def scalar_batch(steps: np.ndarray, times_s: np.ndarray,
                 columns: dict[str, np.ndarray]) -> pa.RecordBatch:
    """One Arrow batch holding many scalar series, each tagged as ``Scalars`` of its entity.

    ``RecordingStream.send_record_batch`` splits it into one chunk per entity, exactly
    what ``send_columns(path, ..., rr.Scalars.columns(...))`` would give, at a fraction of
    the per-call cost (one call for all signals instead of one per signal).

    Parameters
    ----------
    steps
        (N,) control-step indices (the ``step`` timeline).
    times_s
        (N,) run times, s (the ``time`` timeline, stored as integer nanoseconds).
    columns
        Entity path -> (N,) float64 values.
    """
    ns = np.round(np.asarray(times_s, dtype=float) * 1e9).astype(np.int64)
    fields = [pa.field(STEP, pa.int64()), pa.field(TIME, pa.duration("ns"))]
    arrays = [pa.array(steps, type=pa.int64()), pa.array(ns, type=pa.duration("ns"))]
    for path, values in columns.items():
        meta = {**_SCALAR_FIELD_META, b"rerun:entity_path": path.encode()}
        fields.append(pa.field(path, pa.float64(), metadata=meta))
        arrays.append(pa.array(values, type=pa.float64()))
    return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))


# colours of the series families (RGB)
_COLOURS: dict[str, tuple[int, int, int]] = {
    "/state/true": (31, 119, 180), "/state/measured": (255, 127, 14),
    "/reference": (60, 60, 60), "/bounds": (214, 39, 40), "/error/pitch/upper": (214, 39, 40),
    "/error/pitch/lower": (214, 39, 40), "/error/yaw/upper": (214, 39, 40),
    "/error/yaw/lower": (214, 39, 40), "/error": (31, 119, 180),
    "/input/pitch/u_d": (255, 127, 14), "/input/yaw/u_d": (255, 127, 14),
    "/input/pitch/u_sent": (148, 103, 189), "/input/yaw/u_sent": (148, 103, 189),
    "/input/pitch/tau": (44, 160, 44), "/input/yaw/tau": (44, 160, 44),
}


def _style(path: str) -> rr.SeriesLines:
    colour = next((c for prefix, c in sorted(_COLOURS.items(), key=lambda kv: -len(kv[0]))
                   if path == prefix or path.startswith(prefix + "/")), None)
    name = path.strip("/").replace("/", " ")
    if colour is None:
        return rr.SeriesLines(names=[name])
    return rr.SeriesLines(names=[name], colors=[colour])


def default_blueprint() -> rrb.Blueprint:
    """Viewer layout: 3D rig, tracking with bounds, errors with +-k_a, u_d vs tau,
    controller internals and timing."""

    def series(name: str, *contents: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin="/", contents=list(contents))

    tracking = [series(f"{ax} tracking [rad]", f"/state/true/{ax}", f"/state/measured/{ax}",
                       f"/reference/{ax}", f"/bounds/{ax}/**") for ax in AXES]
    errors = [series(f"{ax} error z1 with ±k_a [rad]", f"/error/{ax}/z1", f"/error/{ax}/upper",
                     f"/error/{ax}/lower") for ax in AXES]
    inputs = [series(f"{ax} u_d vs tau [V]", f"/input/{ax}/**") for ax in AXES]
    internals = rrb.Tabs(
        series("|z1|/k_a", "/controller/z1_over_ka/**"),
        series("controller internals", "/controller/**", "/error/*/z2"),
        series("flags", "/flags/**"),
        name="controller")
    timing = series("timing [s]", "/timing/**")
    left = rrb.Vertical(
        rrb.Spatial3DView(name="rig", origin=RIG_ROOT),
        rrb.Tabs(timing, rrb.TextDocumentView(name="run", origin=META_TEXT)),
        row_shares=[3, 2])
    right = rrb.Grid(*tracking, *errors, *inputs, internals, grid_columns=2)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIME), collapse_panels=False)


def _description(meta: dict[str, Any]) -> str:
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


class Recorder:
    """Streams a :class:`~twin.runlog.RunLog` to a rerun recording while the loop runs.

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
        The background thread sends whatever is final this often, s.
    close_on_finish
        Flush and disconnect ``rec`` in :meth:`finish` (the file is then complete).

    Notes
    -----
    :meth:`update` is the only call on the control thread per step: it stores an
    integer. The sender thread holds the GIL while it builds a chunk (a few ms per
    chunk), which a real-time loop sees as jitter of that size every
    ``flush_interval_s``.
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
    ) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        self.rec = rec
        self.model_params = model_params
        self.backlash = backlash
        self.chunk_rows = int(chunk_rows)
        self.flush_interval_s = float(flush_interval_s)
        self.close_on_finish = close_on_finish
        self._runlog: RunLog | None = None
        self._k_a = np.full(2, np.inf)
        self._geometry: RigGeometry | None = None
        self._arrow_scale = ARROW_LENGTH_M / _UNLIMITED_ARROW_V
        self._ready = 0          # rows [0, _ready) are final (written by the control thread)
        self._sent = 0           # rows [0, _sent) have been sent
        self._styled: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._finished = False
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ StepSink
    def start(self, meta: dict[str, Any], runlog: RunLog) -> None:
        """Log the static metadata and the rig, and start the background sender."""
        self._runlog = runlog
        k_a = meta.get("k_a")
        self._k_a = np.full(2, np.inf) if k_a is None else np.asarray(k_a, dtype=float)
        rec = self.rec
        rec.log(META_RUN, rr.AnyValues(run_json=json.dumps(meta), schema=SCHEMA), static=True)
        rec.log(META_TEXT, rr.TextDocument(_description(meta), media_type=rr.MediaType.MARKDOWN),
                static=True)
        try:
            self._start_rig(meta)
        except Exception as exc:  # the 3D view is a nicety; never stop a run for it
            log.warning("3D rig not recorded: %s", exc)
            self._geometry = None
        self._thread = threading.Thread(target=self._run, name="heli2dof-recorder", daemon=True)
        self._thread.start()

    def update(self, n: int) -> None:
        """Step ``n`` (0-based) is stored; rows ``[0, n)`` are final (tau of row n is not)."""
        self._ready = n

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
                self._send_ready()
            outcome = {"steps": int(result.steps), "stopped_early": bool(result.stopped_early),
                       "stop_reason": str(result.stop_reason), "wall_s": float(result.wall_s),
                       "period_s": float(result.period),
                       "error": None if result.error is None else repr(result.error),
                       "recorder_error": None if self.error is None else repr(self.error)}
            self.rec.log(META_OUTCOME, rr.AnyValues(outcome_json=json.dumps(outcome)),
                         static=True)
        finally:
            if self.close_on_finish:
                self.close()

    def close(self) -> None:
        """Flush and disconnect the stream (idempotent)."""
        try:
            self.rec.flush(timeout_sec=30.0)
        except Exception as exc:
            log.error("flushing the recording failed: %s", exc)
        self.rec.disconnect()

    # ------------------------------------------------------------------ internals
    def _start_rig(self, meta: dict[str, Any]) -> None:
        from twin.model_builder import build_model
        from twin.params import HeliParams

        params = self.model_params
        if params is None and isinstance(meta.get("plant"), dict):
            params = HeliParams.from_dict(meta["plant"], origin="run metadata")
        if params is None:
            return
        model = build_model(params, backlash=bool(meta.get("backlash", self.backlash)))
        self._geometry = rig_geometry(model)
        vmax = np.asarray(params.voltage_limits, dtype=float)
        vmax = vmax[np.isfinite(vmax) & (vmax > 0)]
        self._arrow_scale = ARROW_LENGTH_M / (float(vmax.max()) if vmax.size
                                              else _UNLIMITED_ARROW_V)
        log_rig_static(self.rec, self._geometry)

    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            try:
                self._send_ready()
            except Exception as exc:  # keep the loop alive; finish() reports it
                log.error("recorder failed to send rows: %s", exc)
                self.error = exc
                return

    def _send_ready(self) -> None:
        with self._lock:
            ready = self._ready
            while self._sent < ready:
                hi = min(ready, self._sent + self.chunk_rows)
                self._send_rows(self._sent, hi)
                self._sent = hi

    def _send_rows(self, lo: int, hi: int) -> None:
        runlog = self._runlog
        assert runlog is not None
        rec = self.rec
        columns = {}
        for path, values in signal_columns(runlog, lo, hi, self._k_a).items():
            if path not in self._styled:
                if not np.any(np.isfinite(values)):
                    continue  # e.g. the true state of a real rig: never known
                rec.log(path, _style(path), static=True)
                self._styled.add(path)
            columns[path] = values
        steps = np.arange(lo, hi, dtype=np.int64)
        rec.send_record_batch(scalar_batch(steps, runlog.t[lo:hi], columns), index=[STEP, TIME])
        if self._geometry is not None:
            indexes = [rr.TimeColumn(STEP, sequence=steps),
                       rr.TimeColumn(TIME, duration=runlog.t[lo:hi].copy())]
            true = runlog.state_true[lo:hi]
            angles = np.where(np.isfinite(true[:, :2]), true[:, :2],
                              runlog.state_measured[lo:hi, :2])
            for path, cols in rig_columns(self._geometry, {"pitch": angles[:, 0],
                                                           "yaw": angles[:, 1]},
                                          runlog.tau[lo:hi], self._arrow_scale):
                rec.send_columns(path, indexes=indexes, columns=cols)


def recorder_for_cli(
    rrd_path: Path | None,
    spawn: bool = False,
    connect: str | None = None,
    model_params: HeliParams | None = None,
    *,
    recording_id: str | None = None,
    chunk_rows: int = CHUNK_ROWS,
    flush_interval_s: float = FLUSH_INTERVAL_S,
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
        sinks.append(rr.FileSink(str(path)))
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
        rec.set_sinks(*sinks, default_blueprint=default_blueprint())
    except Exception as exc:
        raise RecordingError(f"cannot open the recording sinks: {exc}") from None
    return Recorder(rec, model_params=model_params, chunk_rows=chunk_rows,
                    flush_interval_s=flush_interval_s)
