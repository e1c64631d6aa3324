"""Per-step buffers of a closed-loop run: a preallocated block, or a stream of fixed chunks.

The control loop writes one row per step into fixed numpy arrays (no allocation on the
hot path); recorders read finished rows in batches from another thread.

- :class:`RunLog` is one preallocated block of ``capacity`` rows (episode logs, replay's
  re-simulation, tests); the summary is computed from its arrays.
- :class:`StreamingRunLog` (what :func:`~twin.run.loop.run_closed_loop` writes) holds its
  rows in blocks of ``chunk_rows``: memory is fixed however long the run is. A full chunk is
  *sealed* (its rows are final once the next sample reported the last one's ``tau``): its
  rows feed the summary's running figures (:class:`RunFigures`) and stay readable by the
  recorder (:meth:`StreamingRunLog.window`) until it releases them; the whole-run arrays
  exist only if the log keeps its chunks (assembled on first access).

The float signals share one float64 matrix, :attr:`RunLog.rows`, in the column order of
:data:`ROW_LAYOUT`; ``t``, ``state_measured``, ``u_d`` ... are named column views of it.
The loop stores a whole step with one call, :meth:`RunLog.put_step`: the row's floats
packed into it (``struct``, no numpy call), the sequence number, the flags (one packed
store while their names repeat) and the controller's diagnostics. The ``tau`` column block
holds the ``tau`` a sample *reports* (applied during the previous period), so the ``tau``
view is the same block shifted by one row: ``tau[k]`` (applied during period ``k``) is the
value read at step ``k + 1``.
"""

from __future__ import annotations

import copy
import math
import struct
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.base import ControlOutput, FloatReference, PackedDiagnostics, Reference
from twin.hal.base import StateSample
from twin.run.metrics import RunMetrics

__all__ = ["RunLog", "StreamingRunLog", "RunFigures", "RunLogStreamed", "run_log_bytes",
           "available_memory", "CHUNK_ROWS", "run_figures"]

#: Names of the two-element-per-step signals and their units (for recorders).
VECTOR_SIGNALS: dict[str, str] = {
    "state_true": "rad, rad/s",   # [theta, psi, theta_dot, psi_dot] (4)
    "state_measured": "rad, rad/s",
    "y_d": "rad",
    "yd_dot": "rad/s",
    "yd_ddot": "rad/s^2",
    "u_d": "V",
    "u_sent": "V",
    "tau": "V",
    "rotor_speed": "rad/s",       # [main, tail], where the rig measures them (NaN otherwise)
}

#: Column blocks of :attr:`RunLog.rows`, in order: (name, width; 0 = an (N,) column).
#: ``tau`` is stored as reported by the sample of the step (see the module docstring).
ROW_LAYOUT: tuple[tuple[str, int], ...] = (
    ("t", 0), ("state_measured", 4), ("state_true", 4), ("y_d", 2), ("yd_dot", 2),
    ("yd_ddot", 2), ("u_d", 2), ("u_sent", 2), ("rotor_speed", 2), ("compute_s", 0),
    ("period_s", 0), ("tau", 2))
#: Floats per row of :attr:`RunLog.rows`.
ROW_WIDTH = 25
_NAN4 = [math.nan] * 4
_NAN2 = [math.nan] * 2
#: Room per step for a law's diagnostics (floats; the built-in laws pack 8 to 17) and flags.
_DIAGNOSTIC_FLOATS, _FLAG_BYTES = 32, 8
#: Rows per chunk of a :class:`StreamingRunLog` (4 s at 1 kHz; about 1.4 MB a chunk).
CHUNK_ROWS = 4096
#: Sealed chunks a :class:`StreamingRunLog` that keeps none holds for slow readers before its
#: writer waits for them (the memory bound: this many chunks plus the current one), and the
#: longest wait, s (a reader that stopped reading does not stop the run).
MAX_UNREAD, READER_WAIT_S = 4, 1.0
#: Bytes of a row of :attr:`RunLog.rows`; its packer (native float64, numpy's layout), and
#: those of a sequence number and of ``n`` flags (bool bytes).
_ROW_BYTES = 8 * ROW_WIDTH
_pack_row = struct.Struct(f"{ROW_WIDTH}d").pack_into
_pack_seq = struct.Struct("q").pack_into
_FLAG_PACKS = tuple(struct.Struct(f"{n}?").pack_into for n in range(_FLAG_BYTES + 1))
#: The ``tau`` columns of :attr:`RunLog.rows`.
_TAU_COLS = slice(ROW_WIDTH - 2, ROW_WIDTH)
#: Flags that mean a watchdog held the outputs at zero, and the rig's sensor-fault report.
LATCH_FLAGS, FAULT_FLAG = ("watchdog", "rig_watchdog"), "rig_sensor_fault"


def run_log_bytes(steps: int, keep: bool = True) -> int:
    """Memory a run log of ``steps`` steps holds, bytes (an upper estimate): the float
    rows, the sequence numbers, and room for diagnostics and flags. ``keep`` False: a
    :class:`StreamingRunLog` that keeps no chunks (the current one and at most
    :data:`MAX_UNREAD` its readers have not released yet), whatever ``steps``."""
    per_row = 8 * ROW_WIDTH + 8 + 8 * _DIAGNOSTIC_FLOATS + _FLAG_BYTES
    return int(steps) * per_row if keep else (MAX_UNREAD + 1) * CHUNK_ROWS * per_row


def available_memory() -> int | None:
    """The memory this machine can give a new allocation without swapping, bytes
    (Linux's ``MemAvailable``); ``None`` where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


@dataclass
class RunLog:
    """Buffers for ``capacity`` control steps.

    Attributes
    ----------
    rows
        (N + 1, 25) float64 store of every float signal below (columns: :data:`ROW_LAYOUT`);
        the named signals are (N,) or (N, k) views of it (not contiguous: copy before
        handing one to code that needs contiguous memory).
    t
        Step time, s (rig timestamp of the sample the command was computed from).
    state_true, state_measured
        (N, 4) true and measured [theta, psi, theta_dot, psi_dot].
    y_d, yd_dot, yd_ddot
        (N, 2) reference and its derivatives.
    u_d
        (N, 2) the controller's desired voltages, V.
    u_sent
        (N, 2) the voltages the HAL sent after its safety layer, V.
    tau
        (N, 2) voltages applied by the rig during the period that started at ``t``, V.
    rotor_speed
        (N, 2) measured rotor speeds [main, tail], rad/s, where the rig has tachometers
        (the physical structure); NaN otherwise. ``rotor_speed_measured`` says whether any
        sample carried them.
    seq
        (N,) rig sequence numbers.
    compute_s, period_s
        (N,) controller compute time and loop period, s.
    flags
        Named (N,) boolean arrays (``saturated``, ``watchdog``, ...).
    diagnostics
        Named controller diagnostics, (N,) or (N, k) arrays, created on first use.
    """

    capacity: int
    rows: np.ndarray = field(init=False, repr=False)
    t: np.ndarray = field(init=False)
    state_true: np.ndarray = field(init=False)
    state_measured: np.ndarray = field(init=False)
    y_d: np.ndarray = field(init=False)
    yd_dot: np.ndarray = field(init=False)
    yd_ddot: np.ndarray = field(init=False)
    u_d: np.ndarray = field(init=False)
    u_sent: np.ndarray = field(init=False)
    tau: np.ndarray = field(init=False)
    rotor_speed: np.ndarray = field(init=False)
    rotor_speed_measured: bool = field(init=False, default=False)
    seq: np.ndarray = field(init=False)
    compute_s: np.ndarray = field(init=False)
    period_s: np.ndarray = field(init=False)
    flags: dict[str, np.ndarray] = field(init=False, default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(init=False, default_factory=dict)
    n: int = field(init=False, default=0)
    #: (N, size) store of packed diagnostics; ``diagnostics`` then holds column views of it.
    _packed: np.ndarray | None = field(init=False, default=None, repr=False)
    _packed_layout: object = field(init=False, default=None, repr=False)
    #: (N, 8) store of the first flags: ``flags[name]`` of those are its column views
    #: (``_flag_cols``: name -> column); a step whose flag names are ``_flag_keys``, the
    #: first columns in order, stores them with one ``_flag_pack``.
    _flag_bits: np.ndarray = field(init=False, repr=False)
    _flag_cols: dict[str, int] = field(init=False, default_factory=dict, repr=False)
    _flag_keys: tuple[str, ...] | None = field(init=False, default=None, repr=False)
    _flag_pack: Any = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        c = self.capacity
        self.rows = np.full((c + 1, ROW_WIDTH), np.nan)
        col = 0
        for name, width in ROW_LAYOUT:
            first = 1 if name == "tau" else 0   # tau[k] is reported by sample k + 1
            block = self.rows[first:first + c]
            setattr(self, name, block[:, col] if width == 0 else block[:, col:col + width])
            col += max(width, 1)
        assert col == ROW_WIDTH
        self.seq = np.zeros(c, dtype=np.int64)
        self._flag_bits = np.zeros((c, _FLAG_BYTES), dtype=bool)

    def put_step(self, k: int, t: float, sample: StateSample, ref: Reference,
                 out: ControlOutput, u_sent: np.ndarray, compute_s: float,
                 period_s: float) -> None:
        """Store step ``k`` in one call, and mark rows ``[0, k]`` filled (``n = k + 1``).

        Parameters
        ----------
        k
            Step index, ``0 <= k < capacity``.
        t
            Step time, s (from the run's first sample).
        sample
            The rig's sample the command was computed from; its ``tau`` (applied during
            the previous period) lands in ``tau[k - 1]``, its flags in :attr:`flags`.
        ref
            The reference at ``t``.
        out
            The controller's output (``u_d`` and diagnostics).
        u_sent
            The voltages the HAL sent, V.
        compute_s, period_s
            Controller compute time and loop period, s.

        Raises
        ------
        ValueError
            If a signal is not a float array of its documented shape ((4,) states, (2,)
            pairs), naming the signal; nothing of step ``k`` is stored then.
        """
        if not 0 <= k < self.capacity:
            raise IndexError(f"run log: step {k} outside [0, {self.capacity})")
        true = sample.true_state
        u_d = out.u_d
        rotors = sample.rotor_speed
        try:   # the documented shapes: the row's 25 floats packed into it in one call
            _pack_row(self.rows, k * _ROW_BYTES, t, *sample.state.tolist(),
                      *(_NAN4 if true is None else true.tolist()),
                      *(ref.floats if type(ref) is FloatReference else
                        (*ref.y_d.tolist(), *ref.yd_dot.tolist(), *ref.yd_ddot.tolist())),
                      *u_d.tolist(), *u_sent.tolist(),
                      *(_NAN2 if rotors is None else rotors.tolist()), compute_s, period_s,
                      *sample.tau.tolist())
        except (AttributeError, TypeError, ValueError, struct.error):
            self.rows[k] = math.nan    # the packer may have stored a part of the row
            raise ValueError(_misshapen(sample, ref, u_d, u_sent)) from None
        _pack_seq(self.seq, 8 * k, sample.seq)
        if rotors is not None:
            self.rotor_speed_measured = True
        flags = sample.flags
        if tuple(flags) == self._flag_keys:   # the names of the last step, in its order
            self._flag_pack(self._flag_bits, _FLAG_BYTES * k, *flags.values())
        else:
            self._put_flags(k, flags)
        diag = out.diagnostics
        if type(diag) is PackedDiagnostics and diag.layout is self._packed_layout:
            self._packed[k] = diag.packed      # the one-row-copy path of put_diagnostics
        else:
            self.put_diagnostics(k, diag)
        self.n = k + 1

    def _put_flags(self, k: int, flags: dict[str, bool]) -> None:
        """Step ``k``'s flags one by one (new names get their arrays); where the names are
        the first columns of the flag bytes in order, later steps with the same names store
        them in one call."""
        store = self.flags
        for name, value in flags.items():
            arr = store.get(name)
            if arr is None:
                arr = self.flag(name)
            arr[k] = value
        keys = tuple(flags)
        if keys == tuple(self._flag_cols)[:len(keys)]:
            self._flag_keys, self._flag_pack = keys, _FLAG_PACKS[len(keys)]

    def flag(self, name: str) -> np.ndarray:
        """The (N,) boolean array of flag ``name`` (created on first use)."""
        arr = self.flags.get(name)
        if arr is None:
            cols = self._flag_cols
            if len(cols) < _FLAG_BYTES:   # a column of the flag bytes (one store per step)
                arr = self._flag_bits[:, len(cols)]
                cols[name] = len(cols)
            else:
                arr = np.zeros(self.capacity, dtype=bool)
            self.flags[name] = arr
        return arr

    def put_diagnostics(self, k: int, diagnostics: dict[str, object]) -> None:
        """Store step ``k``'s controller diagnostics (arrays created on first use).

        Diagnostics packed in one flat array (:class:`controllers.base.PackedDiagnostics`)
        are stored with a single row copy; ``diagnostics[name]`` are then column views.
        """
        layout = getattr(diagnostics, "layout", None)
        if layout is not None:
            if self._packed is None and not self.diagnostics:
                self._packed = np.full((self.capacity, layout.size), np.nan)
                self._packed_layout = layout
                for key, (offset, n) in layout.index.items():
                    self.diagnostics[key] = (self._packed[:, offset] if n == 0
                                             else self._packed[:, offset:offset + n])
            if layout is self._packed_layout:
                self._packed[k] = diagnostics.packed
                return
        store = self.diagnostics
        for key, value in diagnostics.items():
            arr = store.get(key)
            if arr is None:
                shape = np.shape(value)
                arr = store[key] = np.full((self.capacity, *shape), np.nan)
            arr[k] = value

    def view(self, name: str) -> np.ndarray:
        """The filled rows of buffer ``name`` (a signal, flag or diagnostic)."""
        if name in self.diagnostics:
            return self.diagnostics[name][: self.n]
        if name in self.flags:
            return self.flags[name][: self.n]
        return getattr(self, name)[: self.n]

    # the interface it shares with StreamingRunLog
    def window(self, lo: int, hi: int) -> tuple[RunLog, int, int]:
        """``(block, first, end)``: global rows ``[lo, end)`` (``end <= hi``) are rows
        ``[lo - first, end - first)`` of ``block`` (here: the log itself)."""
        return self, 0, hi

    def set_final_tau(self, tau: np.ndarray) -> None:
        """The ``tau`` applied during the last stored period (read after the stop)."""
        self.rows[self.n, _TAU_COLS] = tau

    def figures(self, k_a: np.ndarray, split: int = 0) -> RunFigures:
        """:class:`RunFigures` of rows ``[0, split)`` and ``[split, n)``, from the arrays."""
        figs = RunFigures(k_a, split)
        figs.add(self, 0, self.n, 0)
        return figs

    def _adopt_layout(self, other: RunLog) -> None:
        """Create the flags and diagnostics ``other`` has, in its order (a new chunk of a
        stream: the recorder's layout only grows)."""
        self.rotor_speed_measured = other.rotor_speed_measured
        for name in other.flags:
            self.flag(name)
        self._flag_keys, self._flag_pack = other._flag_keys, other._flag_pack  # same columns
        layout = other._packed_layout
        if layout is not None:
            self._packed = np.full((self.capacity, layout.size), np.nan)
            self._packed_layout = layout
            for key, (offset, n) in layout.index.items():
                self.diagnostics[key] = (self._packed[:, offset] if n == 0
                                         else self._packed[:, offset:offset + n])
        for key, arr in other.diagnostics.items():
            if key not in self.diagnostics:
                self.diagnostics[key] = np.full((self.capacity, *arr.shape[1:]), np.nan)


class RunLogStreamed(RuntimeError):
    """The whole run's arrays were asked of a :class:`StreamingRunLog` that kept none."""


class RunFigures:
    """The summary's figures of a run, accumulated block by block.

    Attributes
    ----------
    before, after
        :class:`~twin.run.metrics.RunMetrics` (one rig) of rows ``[0, split)`` (a take-off
        transition) and ``[split, n)`` (the scenario).
    missed
        Samples never read: gaps in the rig's sequence numbers.
    latched
        Steps whose outputs a watchdog held at zero (flags :data:`LATCH_FLAGS`).
    sensor_faults
        Steps whose sample carried the rig's sensor-fault report (:data:`FAULT_FLAG`).
    rows
        Rows added so far (always ``[0, rows)``, in order).
    """

    def __init__(self, k_a: np.ndarray, split: int = 0) -> None:
        self.k_a = np.asarray(k_a, dtype=float)
        self.split = int(split)
        self.before = RunMetrics(1, self.k_a)
        self.after = RunMetrics(1, self.k_a)
        self.missed = self.latched = self.sensor_faults = self.rows = 0
        self._last_seq: int | None = None

    def add(self, block: RunLog, lo: int, hi: int, first: int) -> None:
        """Add rows ``[lo, hi)`` of ``block``, whose row 0 is the run's row ``first``."""
        if hi <= lo:
            return
        if first + lo != self.rows:
            raise ValueError(f"run figures: rows from {first + lo} added after {self.rows}")
        cut = lo + min(max(self.split - first - lo, 0), hi - lo)
        for a, b, metrics in ((lo, cut, self.before), (cut, hi, self.after)):
            if b > a:
                true = block.state_true[a:b, :2]
                angles = np.where(np.isfinite(true), true, block.state_measured[a:b, :2])
                metrics.add((angles - block.y_d[a:b])[:, None], block.u_d[a:b, None],
                            block.tau[a:b, None], u_sent=block.u_sent[a:b, None])
        seq = block.seq[lo:hi]
        prev = seq[0] if self._last_seq is None else self._last_seq
        self.missed += int(np.sum(np.maximum(np.diff(seq, prepend=prev) - 1, 0)))
        self._last_seq = int(seq[-1])
        latched = np.zeros(hi - lo, dtype=bool)
        for name in LATCH_FLAGS:
            if name in block.flags:
                latched |= block.flags[name][lo:hi]
        self.latched += int(np.count_nonzero(latched))
        if FAULT_FLAG in block.flags:
            self.sensor_faults += int(np.count_nonzero(block.flags[FAULT_FLAG][lo:hi]))
        self.rows = first + hi


def run_figures(log: Any, k_a: np.ndarray, split: int = 0) -> RunFigures:
    """:class:`RunFigures` of a run log (``log.figures``), or of any object with a run log's
    arrays and ``n`` (a recording read back)."""
    figures = getattr(log, "figures", None)
    if figures is not None:
        return figures(k_a, split)
    figs = RunFigures(k_a, split)
    figs.add(log, 0, log.n, 0)
    return figs


#: The whole-run arrays of a :class:`RunLog` a :class:`StreamingRunLog` assembles on access.
_WHOLE_RUN = frozenset(name for name, _ in ROW_LAYOUT) | {"rows", "seq", "flags", "diagnostics"}


class StreamingRunLog:
    """A run log in fixed chunks of ``chunk_rows`` rows: bounded memory for runs of any length.

    The write side is :class:`RunLog`'s (``put_step(k, ...)`` with ``k = 0, 1, ...``, ``n``);
    the loop's hot path only adds a subtraction and a comparison. When a chunk is full, the
    next row's sample (which reports the last row's ``tau``) seals it: its rows feed the
    running :class:`RunFigures` (given ``k_a``) on the control thread (a few vectorised
    numpy calls per chunk), and readers (the recorder, :meth:`attach`) read it through
    :meth:`window` until they :meth:`release` it.

    Parameters
    ----------
    k_a
        Output-error bound [pitch, yaw], rad, of the running figures (:meth:`figures`);
        None: none (then only a kept log gives figures, from its arrays).
    chunk_rows
        Rows per chunk (default :data:`CHUNK_ROWS`).
    keep
        Keep every sealed chunk: the whole-run arrays (``t``, ``state_true``, ...,
        ``rows``, ``seq``, ``flags``, ``diagnostics``, :meth:`view`) are then assembled into
        one :class:`RunLog` on first access (the API's default). False: sealed chunks are
        dropped once the figures and every reader have them (memory: a few chunks however
        long the run), and the whole-run arrays raise :class:`RunLogStreamed`.
    capacity
        The most rows the run may write (informational; nothing is allocated for it).
    """

    def __init__(self, k_a: np.ndarray | None = None, *, chunk_rows: int | None = None,
                 keep: bool = True, capacity: int | None = None) -> None:
        chunk_rows = CHUNK_ROWS if chunk_rows is None else chunk_rows
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        if not keep and k_a is None:
            raise ValueError("a run log that keeps no chunks needs k_a for its figures")
        self.chunk_rows = int(chunk_rows)
        self.keep = bool(keep)
        self.capacity = capacity
        self.n = 0
        self._figures = None if k_a is None else RunFigures(k_a)
        self._lock = threading.Lock()
        self._released = threading.Condition(self._lock)
        #: (the run's row of the current chunk's row 0, the current chunk): one attribute,
        #: so that a roll commits in one store (a stop signal may land on any bytecode)
        self._at: tuple[int, RunLog] = (0, RunLog(self.chunk_rows))
        #: sealed blocks: (the run's row of their row 0, block, rows held)
        self._sealed: list[tuple[int, RunLog, int]] = []
        self._readers: dict[int, int] = {}   # reader -> rows it released
        self._next_reader = 0
        self._whole: tuple[int, RunLog] | None = None

    @property
    def rotor_speed_measured(self) -> bool:
        """Some sample carried measured rotor speeds (the flag is carried into new chunks)."""
        return self._at[1].rotor_speed_measured

    @property
    def held_chunks(self) -> int:
        """Blocks in memory now (sealed ones and the current one)."""
        return len(self._sealed) + 1

    def put_step(self, k: int, t: float, sample: StateSample, ref: Reference,
                 out: ControlOutput, u_sent: np.ndarray, compute_s: float,
                 period_s: float) -> None:
        """Store step ``k`` (see :meth:`RunLog.put_step`); ``k`` follows the last one."""
        first, cur = self._at
        i = k - first
        if i >= self.chunk_rows:
            self._roll(k, sample)
            first, cur = self._at
            i = 0
        cur.put_step(i, t, sample, ref, out, u_sent, compute_s, period_s)
        self.n = k + 1

    def put_diagnostics(self, k: int, diagnostics: dict[str, object]) -> None:
        """Store step ``k``'s diagnostics (``k`` in the current chunk)."""
        first, cur = self._at
        cur.put_diagnostics(k - first, diagnostics)

    def flag(self, name: str) -> np.ndarray:
        """The current chunk's boolean array of flag ``name`` (created on first use)."""
        return self._at[1].flag(name)

    def set_final_tau(self, tau: np.ndarray) -> None:
        """The ``tau`` applied during the last stored period (read after the stop)."""
        first, cur = self._at
        cur.rows[self.n - first, _TAU_COLS] = tau
        self._whole = None

    def _roll(self, k: int, sample: StateSample) -> None:
        """Seal the full current chunk and start a new one at step ``k``.

        A stop signal (:class:`KeyboardInterrupt`) may land on any line of it: the new
        state is built aside and committed by single stores, the figures first (with the
        sealed rows) and then the current chunk, so that whichever store the stop
        precedes, the log's rows, figures and ``n`` still agree (the figures skip the rows
        they hold, the current-chunk lookups find the sealed chunk).
        """
        c = self.chunk_rows
        first, old = self._at
        if k != first + c:
            raise ValueError(f"run log: step {k} after step {self.n - 1} (steps go in order)")
        old.rows[c, _TAU_COLS] = sample.tau      # the last row's tau, reported now
        new = RunLog(c)
        new._adopt_layout(old)
        if self._figures is not None:
            figures = copy.deepcopy(self._figures)   # a half-added block is never seen
            figures.add(old, 0, c, first)
            self._figures = figures
        with self._lock:
            self._sealed.append((first, old, c))
            self._at = (k, new)
            self._drop()
            # backpressure: a writer faster than its readers (a lockstep twin stepping far
            # above real time) waits for them rather than hold ever more chunks
            while (not self.keep and self._readers and len(self._sealed) > MAX_UNREAD
                   and self._released.wait(READER_WAIT_S)):
                pass

    def _drop(self) -> None:
        """Forget sealed chunks nobody needs (not kept, released by every reader)."""
        if self.keep:
            return
        done = min(self._readers.values(), default=self._at[0])
        while self._sealed and self._sealed[0][0] + self._sealed[0][2] <= done:
            self._sealed.pop(0)

    # ------------------------------------------------------------------ readers
    def attach(self) -> int:
        """Register a reader: sealed chunks are kept until it releases them (:meth:`release`)."""
        with self._lock:
            reader = self._next_reader
            self._next_reader += 1
            self._readers[reader] = 0
            return reader

    def release(self, reader: int, rows: int) -> None:
        """Reader ``reader`` needs no row before ``rows`` any more."""
        with self._lock:
            if reader in self._readers:
                self._readers[reader] = max(self._readers[reader], int(rows))
                self._drop()
                self._released.notify_all()

    def detach(self, reader: int) -> None:
        """Reader ``reader`` reads no more (its chunks may go)."""
        with self._lock:
            self._readers.pop(reader, None)
            self._drop()
            self._released.notify_all()

    def window(self, lo: int, hi: int) -> tuple[RunLog, int, int]:
        """``(block, first, end)``: the run's rows ``[lo, end)`` (``end <= hi``, one block)
        are rows ``[lo - first, end - first)`` of ``block``.

        Raises
        ------
        RunLogStreamed
            If row ``lo`` was dropped (released by every reader, not kept).
        """
        with self._lock:
            first, cur = self._at
            if lo >= first:
                return cur, first, hi
            for first, block, rows in self._sealed:
                if first <= lo < first + rows:
                    return block, first, min(hi, first + rows)
        raise RunLogStreamed(f"run log: row {lo} was streamed away (released, not kept)")

    def gather(self, lo: int, hi: int) -> tuple[RunLog, int]:
        """``(block, lo)``: the run's rows ``[lo, hi)`` in one :class:`RunLog` (a copy where
        they span chunks, so that a reader sends them in one piece).

        Raises
        ------
        RunLogStreamed
            If a row of the range was dropped.
        """
        block, first, end = self.window(lo, hi)
        if end >= hi:
            return block, first
        pieces = []
        at = lo
        while at < hi:
            block, first, end = self.window(at, hi)
            pieces.append((first, block, at - first, end - at))
            at = end
        return _merge(pieces, hi - lo), lo

    # ------------------------------------------------------------------ the whole run
    def figures(self, k_a: np.ndarray, split: int = 0) -> RunFigures:
        """:class:`RunFigures` of rows ``[0, split)`` and ``[split, n)``: the running figures
        (with the current chunk's rows) where they were accumulated against ``k_a`` and
        ``split``, else from the whole-run arrays (a kept log).

        Raises
        ------
        RunLogStreamed
            The log kept no chunks and its figures are of another ``k_a`` or ``split``.
        """
        figs = self._figures
        k_a = np.asarray(k_a, dtype=float)
        # the same partition of the n rows (a run that stopped during its take-off has fewer
        # rows than the split marked at its start)
        if (figs is not None and min(figs.split, self.n) == min(int(split), self.n)
                and figs.k_a.shape == k_a.shape and np.array_equal(figs.k_a, k_a)):
            figs = copy.deepcopy(figs)
            first, cur = self._at
            figs.add(cur, figs.rows - first, self.n - first, first)
            return figs
        if not self.keep:
            raise RunLogStreamed(
                f"run log: figures were accumulated against k_a "
                f"{None if figs is None else figs.k_a} and split "
                f"{None if figs is None else figs.split}, not {k_a} and {split} "
                "(the log kept no chunks: pass keep_log=True)")
        return self.assembled().figures(k_a, split)

    def mark_segment(self, split: int) -> None:
        """The running figures' split (:class:`RunFigures`): the end of a take-off
        transition; set it before row ``split`` is sealed."""
        figs = self._figures
        if figs is not None:
            if figs.rows > split:
                raise ValueError(f"run log: rows up to {figs.rows} are already summed")
            figs.split = int(split)

    def assembled(self) -> RunLog:
        """The whole run as one :class:`RunLog` of ``n`` rows (built on first access and
        after new rows; the sealed chunks are then replaced by it).

        Raises
        ------
        RunLogStreamed
            If the log keeps no chunks.
        """
        if not self.keep:
            raise RunLogStreamed(
                "run log: the whole run's arrays were not kept (it streamed to the recorder "
                "and the running figures): pass keep_log=True to run_closed_loop")
        with self._lock:
            if self._whole is not None and self._whole[0] == self.n:
                return self._whole[1]
            n, (first, cur) = self.n, self._at
            # a stop between a roll's two stores leaves the sealed chunk current too
            sealed = [p for p in self._sealed if p[0] < first]
            pieces = [*sealed, (first, cur, n - first)]
            whole = RunLog(n)
            for start, block, rows in pieces:
                whole.rows[start:start + rows] = block.rows[:rows]
                whole.seq[start:start + rows] = block.seq[:rows]
            whole.rows[n] = cur.rows[n - first]     # the last row's tau
            whole.rotor_speed_measured = cur.rotor_speed_measured
            _assemble_named(whole, pieces, "flags")
            layouts = {id(b._packed_layout) for _, b, _ in pieces}
            layout = pieces[-1][1]._packed_layout
            if layout is not None and len(layouts) == 1:
                whole._packed = np.full((max(n, 1), layout.size), np.nan)
                for start, block, rows in pieces:
                    whole._packed[start:start + rows] = block._packed[:rows]
                whole._packed_layout = layout
                for key, (offset, width) in layout.index.items():
                    whole.diagnostics[key] = (whole._packed[:, offset] if width == 0
                                              else whole._packed[:, offset:offset + width])
            _assemble_named(whole, pieces, "diagnostics")
            whole.n = n
            # the sealed rows now live in `whole`: one copy of the run, not two
            self._sealed = [(0, whole, first)] if first else []
            self._whole = (n, whole)
            return whole

    def view(self, name: str) -> np.ndarray:
        """The filled rows of buffer ``name`` of the whole run (see :meth:`assembled`)."""
        return self.assembled().view(name)

    def __getattr__(self, name: str) -> Any:
        if name in _WHOLE_RUN:
            return getattr(self.assembled(), name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


def _merge(pieces: list[tuple[int, RunLog, int, int]], n: int) -> RunLog:
    """One :class:`RunLog` of ``n`` rows from ``(first, block, start, rows)`` pieces: rows
    ``[start, start + rows)`` of each block, in order (each block's row after its last
    holds that row's tau). Flags and diagnostics missing in a piece are False and NaN."""
    out = RunLog(n)
    at = 0
    for _, block, start, rows in pieces:
        out.rows[at:at + rows + 1] = block.rows[start:start + rows + 1]
        out.seq[at:at + rows] = block.seq[start:start + rows]
        at += rows
    last = pieces[-1][1]
    out.rotor_speed_measured = last.rotor_speed_measured
    for kind in ("flags", "diagnostics"):
        store = getattr(out, kind)
        for _, block, _, _ in pieces:
            for key, arr in getattr(block, kind).items():
                if key not in store:
                    store[key] = np.full((max(n, 1), *arr.shape[1:]),
                                         False if kind == "flags" else np.nan, dtype=arr.dtype)
        at = 0
        for _, block, start, rows in pieces:
            for key, arr in getattr(block, kind).items():
                store[key][at:at + rows] = arr[start:start + rows]
            at += rows
    return out


def _assemble_named(whole: RunLog, pieces: list[tuple[int, RunLog, int]], kind: str) -> None:
    """Fill ``whole.flags`` or ``whole.diagnostics`` from the pieces (missing in a piece:
    False or NaN), in the order the names first appeared."""
    store = getattr(whole, kind)
    for _, block, _ in pieces:
        for key, arr in getattr(block, kind).items():
            if key not in store:
                fill = False if kind == "flags" else np.nan
                store[key] = np.full((max(whole.capacity, 1), *arr.shape[1:]), fill,
                                     dtype=arr.dtype)
    packed = {} if whole._packed_layout is None else whole._packed_layout.index
    for key, dest in store.items():
        if kind == "diagnostics" and key in packed:
            continue
        for start, block, rows in pieces:
            src = getattr(block, kind).get(key)
            if src is not None:
                dest[start:start + rows] = src[:rows]


def _misshapen(sample: StateSample, ref: Reference, u_d: Any, u_sent: Any) -> str:
    """Which signal of a step is not a float array of its documented shape."""
    signals = [("state", sample.state, 4), ("true_state", sample.true_state, 4),
               ("y_d", ref.y_d, 2), ("yd_dot", ref.yd_dot, 2), ("yd_ddot", ref.yd_ddot, 2),
               ("u_d", u_d, 2), ("u_sent", u_sent, 2), ("tau", sample.tau, 2)]
    for name, value, n in signals:
        if name == "true_state" and value is None:
            continue
        if not (isinstance(value, np.ndarray) and value.shape == (n,)
                and np.issubdtype(value.dtype, np.number)):
            got = (f"shape {value.shape}" if isinstance(value, np.ndarray)
                   else f"{type(value).__name__} {value!r}")
            return f"run log: '{name}' must be a float array of shape ({n},), got {got}"
    return "run log: the step's time or timings are not numbers"
