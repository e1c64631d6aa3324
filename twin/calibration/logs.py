"""Experiment logs for calibration: read a rig's log and check that it can be fitted.

Three formats, one result (:class:`ExperimentLog`):

* this project's ``.rrd`` (from the twin or from a MAVLink rig): the measured angles, the
  voltages the HAL sent (``u_sent``, after the safety layer), the recorded lock;
* CSV with a header row (plain or gzip-compressed, ``.csv.gz``); ``columns`` maps the roles
  ``time, Vp, Vy, theta, psi`` (and the rotor speeds ``wp, wy`` where the rig has
  tachometers) to column names, in SI units (s, V, rad, rad/s);
* MATLAB/QUARC ``.mat``: a "To File" array whose row 0 is time; ``columns`` names rows by
  index (``theta=2``), or ``VAR:ROW`` when the file holds several arrays.

The columns of a locked axis and a voltage that was zero throughout may be left out. A log
whose voltages are zero throughout (a spin-down, a free swing after a hand release) is
legitimate: with the rotors still it determines the frictions and the inertia ratios. Every
problem raises :class:`LogError` with a message that names the file and the column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.calibration.numbers import finite_number
from twin.errors import TwinError
from twin.plant.model_builder import LOCKS
from twin.plant.params import HeliParams

__all__ = ["Column", "ExperimentLog", "LogError", "ROLES", "UNITS", "parse_columns",
           "lock_hint", "read_log", "sign_hint",
           "MIN_DURATION_S", "DEGREES_PITCH_RAD", "DEGREES_YAW_RAD"]

#: Signal roles of a log, in SI units: time s, voltages V, angles rad, rotor speeds rad/s.
ROLES = ("time", "Vp", "Vy", "theta", "psi", "wp", "wy")
#: Shortest log that calibrate accepts, s (also at least the base's pitch time constant).
MIN_DURATION_S = 2.0
#: A pitch angle beyond this (rad) cannot be in radians: the rig's stops lie inside +-pi/2.
DEGREES_PITCH_RAD = math.pi / 2
#: A yaw angle beyond this (rad, five turns) is taken for degrees, unless its unit is declared
#: (``psi=COLUMN:rad``: the AERO's slip ring lets yaw turn any number of times).
DEGREES_YAW_RAD = 10 * math.pi
#: An undeclared rotor speed beyond this many times the motor's no-load speed at its voltage
#: limit (V_max / Ke, rad/s) is taken for rpm (2 pi / 60 rad/s): rad/s cannot get there.
RPM_FACTOR = 1.5
#: Relative spread of the sample interval beyond which time is "not evenly spaced".
SPACING_TOLERANCE = 0.5
#: An undeclared time column stepping by more than this (s: a rate under 10 Hz) is taken for
#: milliseconds: a log of the rig's dynamics (time constants of a tenth of a second) is
#: sampled faster, and a 500 Hz log in ms (steps of 2.0) ran as a 0.5 Hz one of 5000 s.
MS_SAMPLE_PERIOD_S = 0.1
#: Window of the local cubic fit that estimates a cut log's initial rates, s.
RATE_WINDOW_S = 0.1


class LogError(TwinError, ValueError):
    """A log cannot be calibrated from; the message names the file and the column."""


@dataclass
class ExperimentLog:
    """One experiment, resampled to nothing: the rig's own samples.

    Attributes
    ----------
    path
        The file it came from.
    t
        (N,) time, s, starting at 0.
    u
        (N, 2) voltages [Vp, Vy] applied in each period (held until the next sample), V.
    y
        (N, 2) measured angles [theta, psi], rad; a column of NaN where the axis is locked or
        not measured.
    lock
        ``"yaw"``, ``"pitch"`` or None.
    rate0
        Initial rates [theta_dot, psi_dot], rad/s (from the log where it has them, else 0:
        a log should start at rest).
    quantum
        Encoder quantum [pitch, yaw] seen in the log, rad (0 where none is seen).
    w
        (N, 2) measured rotor speeds [main, tail], rad/s; a column of NaN where the log has
        none (a rig without tachometers).
    """

    path: Path
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    lock: str | None = None
    rate0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    quantum: np.ndarray = field(default_factory=lambda: np.zeros(2))
    w: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.w is None:
            self.w = np.full((len(self.t), 2), np.nan)

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def period(self) -> float:
        """Sample period, s."""
        return float((self.t[-1] - self.t[0]) / (self.n - 1))

    @property
    def measured_axes(self) -> tuple[int, ...]:
        """Indices (0 pitch, 1 yaw) of the axes with a measured angle."""
        return tuple(i for i in range(2) if np.isfinite(self.y[:, i]).all())

    @property
    def measured_speeds(self) -> tuple[int, ...]:
        """Indices (0 main, 1 tail) of the rotors with a measured speed."""
        return tuple(i for i in range(2) if np.isfinite(self.w[:, i]).all())

    @property
    def initial_state(self) -> np.ndarray:
        """[theta, psi, theta_dot, psi_dot] at the first sample (0 for an absent angle)."""
        return np.concatenate([np.nan_to_num(self.y[0], nan=0.0), self.rate0])

    def head(self, n: int) -> ExperimentLog:
        """The first ``n`` samples as a log of its own."""
        return ExperimentLog(self.path, self.t[:n], self.u[:n], self.y[:n], self.lock,
                             self.rate0, self.quantum, self.w[:n])

    def after(self, seconds: float) -> ExperimentLog:
        """The log from ``seconds`` on, time restarting at 0, its initial rates estimated
        from the measured angles there (a local cubic fit over :data:`RATE_WINDOW_S`): a
        free swing or spin-down after a hand release starts in motion."""
        k = int(np.searchsorted(self.t, self.t[0] + seconds - 1e-9 * self.period))
        if k == 0:
            return self
        if self.n - k < 3:
            raise LogError(f"{self.path}: --start {seconds:g} s leaves {self.n - k} samples")
        rate0 = np.zeros(2)
        half = max(3, int(round(0.5 * RATE_WINDOW_S / self.period)))
        for ax in self.measured_axes:
            lo, hi = max(0, k - half), min(self.n, k + half + 1)
            tt = self.t[lo:hi] - self.t[k]
            rate0[ax] = float(np.polyfit(tt, self.y[lo:hi, ax], 3)[2])
        return ExperimentLog(self.path, self.t[k:] - self.t[k], self.u[k:], self.y[k:],
                             self.lock, rate0, self.quantum, self.w[k:])


#: Units a column may declare (``ROLE=COLUMN:UNIT``), by role kind, with the factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "voltage": {"V": 1.0},
    "speed": {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0},
}
_KIND = {"time": "time", "Vp": "voltage", "Vy": "voltage", "theta": "angle", "psi": "angle",
         "wp": "speed", "wy": "speed"}


@dataclass(frozen=True)
class Column:
    """Where one role's signal is in a file and how it converts to SI.

    Written ``[-]NAME[:UNIT][@OFFSET]`` in ``--columns``: a leading ``-`` flips the sign (a
    rig whose positive direction is the other way), ``UNIT`` one of :data:`UNITS` for the
    role (default SI: s, V, rad), ``OFFSET`` a number in the role's SI unit added after
    sign and unit (a frame shift: ``theta=pitch_angle@-1.094`` puts a log zeroed at its
    rest into a parameter file's level frame).
    """

    name: str             #: header name (CSV) or row reference (MAT)
    factor: float = 1.0   #: multiplies the file's values into SI, sign included
    unit: str | None = None
    offset: float = 0.0   #: added to the SI values (after ``factor``)

    @classmethod
    def parse(cls, role: str, text: str) -> Column:
        """``"-pitch_angle:deg"`` for role ``theta`` -> ``Column("pitch_angle", -pi/180)``;
        ``"pitch_angle@-1.094"`` -> ``Column("pitch_angle", 1.0, None, -1.094)``.

        Raises
        ------
        LogError
            On a unit that does not fit the role.
        """
        sign = 1.0
        name = text.strip()
        offset = 0.0
        head, at, tail = name.rpartition("@")
        if at:
            try:
                offset = finite_number(tail)
            except ValueError as exc:
                raise LogError(f"--columns: offset {tail!r} of {role} {exc} (write "
                               "NAME@OFFSET, e.g. pitch_angle@-1.094)") from None
            name = head.strip()
        if name.startswith("-"):
            sign, name = -1.0, name[1:].strip()
        units = UNITS[_KIND[role]]
        head, sep, unit = name.rpartition(":")
        if sep and unit in units:
            name = head
        elif sep and not unit.isdigit() and unit not in units:
            known = {u for table in UNITS.values() for u in table}
            if unit in known or unit.isalpha():
                raise LogError(f"--columns: unit '{unit}' does not apply to {role} (units: "
                               f"{', '.join(units)})")
            unit = ""
        else:
            unit = ""
        if not name:
            raise LogError(f"--columns: entry for {role!r} names no column")
        return cls(name, sign * units.get(unit, 1.0), unit or None, offset)

    def __str__(self) -> str:
        return self.name


def parse_columns(spec: str | None) -> dict[str, str]:
    """``"time=t,Vp=pitch_voltage"`` -> ``{"time": "t", "Vp": "pitch_voltage"}``.

    Each value may carry a sign and a unit (:class:`Column`): ``theta=-pitch_angle:deg``.

    Raises
    ------
    LogError
        On an unknown role, a malformed entry or a unit that does not fit the role.
    """
    if not spec:
        return {}
    out: dict[str, str] = {}
    for item in spec.split(","):
        role, sep, name = item.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or not role or not name:
            raise LogError(f"--columns: entry {item!r} is not ROLE=COLUMN")
        if role not in ROLES:
            raise LogError(f"--columns: unknown role {role!r} (roles: {', '.join(ROLES)})")
        if role in out:
            raise LogError(f"--columns: role {role!r} given twice")
        Column.parse(role, name)                   # check sign and unit now
        out[role] = name
    return out


def _quantum(angle: np.ndarray) -> float:
    """Smallest step of an encoder-quantised angle (0 if the signal is not quantised)."""
    steps = np.abs(np.diff(angle))
    steps = steps[steps > 1e-12]
    if len(steps) < 3:
        return 0.0
    q = float(np.min(steps))
    # quantised: every value an integer multiple of the quantum (to float precision)
    k = (angle - angle[0]) / q      # from the first sample: a frame shift keeps the grid
    # (to a twentieth of a count: a log printed with few decimals rounds each value)
    return q if np.max(np.abs(k - np.round(k))) < 0.05 else 0.0


def _check(path: Path, names: dict[str, str], t: np.ndarray, u: np.ndarray, y: np.ndarray,
           w: np.ndarray, base: HeliParams, declared: frozenset[str] = frozenset()) -> None:
    """The bad-log checks shared by every format."""
    arrays = {"time": t, "Vp": u[:, 0], "Vy": u[:, 1], "theta": y[:, 0], "psi": y[:, 1],
              "wp": w[:, 0], "wy": w[:, 1]}
    for role, arr in arrays.items():
        if role not in names:
            continue
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            raise LogError(f"{path}: column '{names[role]}' ({role}) holds NaN or Inf at "
                           f"sample {bad[0]} (of {len(arr)})")
    col = names["time"]
    if len(t) < 3:
        raise LogError(f"{path}: column '{col}' has {len(t)} samples; too short to fit")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise LogError(f"{path}: column '{col}' (time) is not increasing at sample {k + 1} "
                       f"({float(t[k])!r} -> {float(t[k + 1])!r} s)")
    med = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - med) > SPACING_TOLERANCE * med)
    if len(off):
        k = int(off[0])
        raise LogError(f"{path}: column '{col}' (time) is not evenly spaced: interval "
                       f"{dt[k]:.6g} s at sample {k + 1} against a median of {med:.6g} s "
                       "(resample the log to a fixed rate)")
    if "time" not in declared and med > MS_SAMPLE_PERIOD_S:
        raise LogError(f"{path}: column '{col}' (time) steps by {med:.6g} (median): in "
                       f"seconds a {1 / med:.3g} Hz log, too slow for the rig's dynamics, in "
                       f"milliseconds a {1e3 / med:.4g} Hz one; declare the unit (--columns "
                       f"time={col}:ms) or convert the column to seconds (a log that slow "
                       f"in seconds: declare it, --columns time={col}:s)")
    duration = float(t[-1] - t[0])
    # the hinge's Jp and the mass's lever (equations.pitch_inertia without the physical
    # beam and rotors: a physical base's true 0.02 kg m^2 would ask 6 s of an AERO log)
    j_pitch = base.Jp + base.m * (base.L**2 + base.h**2)
    t_mech = j_pitch / base.Dp if base.Dp > 0 else 0.0
    need = max(MIN_DURATION_S, min(t_mech, 10.0))
    if duration < need:
        raise LogError(f"{path}: column '{col}' spans {duration:.3g} s; too short for the "
                       f"dynamics (at least {need:.3g} s: the base's pitch time constant "
                       f"(Jp + m (L^2 + h^2)) / Dp = {t_mech:.3g} s, and never under "
                       f"{MIN_DURATION_S:g} s)")
    for role, limit in (("theta", DEGREES_PITCH_RAD), ("psi", DEGREES_YAW_RAD)):
        arr = arrays[role]
        if role == "psi" and role in declared:
            continue        # a slip ring's yaw may turn any number of times in its unit
        if role in names and np.max(np.abs(arr)) > limit and role in declared:
            raise LogError(f"{path}: column '{names[role]}' ({role}) reaches "
                           f"{np.max(np.abs(arr)):.4g} rad in the declared unit, beyond "
                           f"{limit:.4g} rad: check the unit and the column")
        if role in names and np.max(np.abs(arr)) > limit:
            raise LogError(f"{path}: column '{names[role]}' ({role}) reaches "
                           f"{np.max(np.abs(arr)):.4g}, beyond {limit:.4g} rad: it looks like "
                           f"degrees; declare the unit (--columns {role}=COLUMN:deg) or "
                           "convert the log to radians " + (
                               "(a yaw in radians that turns more than five times, on a slip "
                               "ring: declare it, --columns psi=COLUMN:rad)" if role == "psi"
                               else "(radians in a frame zeroed far from level: shift it, "
                               f"--columns {role}=COLUMN@OFFSET)"))
    for i, role in enumerate(("Vp", "Vy")):
        vmax = float(base.voltage_limits[i])
        peak = float(np.max(np.abs(u[:, i])))
        if role in names and math.isfinite(vmax) and peak > vmax * (1 + 1e-9):
            raise LogError(f"{path}: column '{names[role]}' ({role}) reaches {peak:.4g} V, "
                           f"beyond the base's limit of {vmax:g} V (wrong --params, or the "
                           "voltage is scaled)")
    _check_speed_unit(path, names, w, base, declared)


def _check_speed_unit(path: Path, names: dict[str, str], w: np.ndarray, base: HeliParams,
                      declared: frozenset[str]) -> None:
    """Refuse an undeclared rotor speed (rad/s) faster than its motor can turn: rpm."""
    emfs = (base.motor_emf_pitch, base.motor_emf_yaw)
    for i, role in enumerate(("wp", "wy")):
        vmax, ke = float(base.voltage_limits[i]), float(emfs[i])
        if role not in names or role in declared or not (ke > 0 and math.isfinite(vmax)):
            continue
        limit = RPM_FACTOR * vmax / ke
        peak = float(np.max(np.abs(w[:, i])))
        if peak > limit:
            raise LogError(f"{path}: column '{names[role]}' ({role}) reaches {peak:.4g}, "
                           f"beyond {limit:.4g} rad/s ({RPM_FACTOR:g} x the motor's no-load "
                           f"speed at {vmax:g} V, V / Ke): it looks like rpm; declare the "
                           f"unit (--columns {role}=COLUMN:rpm), or {role}=COLUMN:rad/s if "
                           "it is rad/s")


def _check_offsets(path: Path, cols: dict[str, np.ndarray], specs: dict[str, Column]) -> None:
    """Refuse an angle offset (``ROLE=COLUMN@OFFSET``) that carries the column past the
    angle range, naming the offset, not the unit: ``OFFSET`` is in SI (rad) even for a
    ``:deg`` column, and a user who wrote it in degrees has the column and unit right.
    ``cols``: the columns in SI before their offsets.

    Raises
    ------
    LogError
        If the offset carries an angle column beyond :data:`DEGREES_PITCH_RAD` (pitch) or
        :data:`DEGREES_YAW_RAD` (yaw; a yaw column with a declared unit, ``psi=COL:rad``,
        may turn any number of times, as the column itself may).
    """
    for role, limit in (("theta", DEGREES_PITCH_RAD), ("psi", DEGREES_YAW_RAD)):
        spec = specs.get(role)
        if spec is None or spec.offset == 0.0 or role not in cols:
            continue
        if role == "psi" and spec.unit is not None:
            continue            # a declared yaw may turn any number of times (a slip ring)
        raw = float(np.nanmax(np.abs(cols[role]))) if len(cols[role]) else 0.0
        peak = float(np.nanmax(np.abs(cols[role] + spec.offset))) if len(cols[role]) else 0.0
        if not peak > limit or raw > limit:
            continue                        # in range, or out of range without it too
        hint = ""
        if abs(math.radians(spec.offset)) <= limit:
            hint = (f"; if {spec.offset:g} is in degrees, write "
                    f"@{math.radians(spec.offset):.6g}")
        raise LogError(f"{path}: the offset @{spec.offset:g} of {role} (column "
                       f"'{spec.name}') carries it to {peak:.4g} rad, beyond {limit:.4g} rad; "
                       f"the column itself peaks at {raw:.4g} rad. OFFSET is in SI (rad), "
                       f"added after the sign and unit, even for a :deg column{hint}")


def _assemble(path: Path, cols: dict[str, np.ndarray], names: dict[str, str],
              lock: str | None, base: HeliParams, rate0: np.ndarray | None = None,
              quantum: np.ndarray | None = None,
              declared: set[str] | frozenset[str] = frozenset()) -> ExperimentLog:
    n = len(cols["time"])
    t = np.asarray(cols["time"], dtype=float)
    u = np.column_stack([np.asarray(cols.get(r, np.zeros(n)), dtype=float) for r in ("Vp", "Vy")])
    y = np.column_stack([np.asarray(cols.get(r, np.full(n, np.nan)), dtype=float)
                         for r in ("theta", "psi")])
    w = np.column_stack([np.asarray(cols.get(r, np.full(n, np.nan)), dtype=float)
                         for r in ("wp", "wy")])
    _check(path, names, t, u, y, w, base, frozenset(declared))
    if np.isfinite(w).any() and not getattr(base, "physical", False):
        raise LogError(f"{path}: rotor-speed columns (wp, wy) need a base of the physical "
                       f"structure; '{base.name}' is "
                       f"{getattr(base, 'structure', 'ideal')} (it has no rotors)")
    if lock is not None:   # the locked axis carries no information (and may be absent)
        y[:, 1 if lock == "yaw" else 0] = np.nan
    axes = [i for i in range(2) if np.isfinite(y[:, i]).all()]
    if not axes:
        need = "theta" if lock != "pitch" else "psi"
        raise LogError(f"{path}: no measured angle: column for role '{need}' is missing "
                       f"(map it with --columns {need}=COLUMN)")
    if quantum is None:
        quantum = np.array([_quantum(y[:, i]) if i in axes else 0.0 for i in range(2)])
    return ExperimentLog(path, t - t[0], u, y, lock,
                         np.zeros(2) if rate0 is None else rate0, quantum, w)


def _is_number(cell: str) -> bool:
    """Whether a CSV cell reads as a float."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_csv(path: Path, names: dict[str, str]) -> dict[str, np.ndarray]:
    import gzip

    opener = gzip.open if path.name.lower().endswith(".gz") else open
    try:
        with opener(path, "rt", newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            rows = [r for r in reader if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise LogError(f"{path}: cannot read: {exc}") from None
    if not header:
        raise LogError(f"{path}: empty file (a CSV log needs a header row and rows of data)")
    if not rows:
        raise LogError(f"{path}: no data after the header (the header has: "
                       f"{', '.join(header)}): the log holds no samples")
    out: dict[str, np.ndarray] = {}
    for role, name in names.items():
        if name not in header:
            raise LogError(f"{path}: column '{name}' (for {role}) not found; the header has: "
                           f"{', '.join(header)}")
        j = header.index(name)
        values = np.empty(len(rows))
        for i, row in enumerate(rows):
            try:
                values[i] = float(row[j])
            except (ValueError, IndexError):
                cell = row[j] if j < len(row) else "<missing>"
                hint = ("; row 2 looks like a row of units: delete it, and declare each "
                        "column's unit in --columns (for example theta=COLUMN:deg)"
                        if i == 0 and not any(_is_number(c) for c in row) else "")
                raise LogError(f"{path}: column '{name}' row {i + 2}: {cell!r} is not a "
                               f"number{hint}") from None
        out[role] = values
    return out


def _read_mat(path: Path, names: dict[str, str]) -> dict[str, np.ndarray]:
    import scipy.io

    try:
        data = scipy.io.loadmat(str(path))
    except (OSError, ValueError, NotImplementedError,
            scipy.io.matlab.MatReadError) as exc:    # (an empty or truncated file)
        raise LogError(f"{path}: not a readable MATLAB file: {exc}") from None
    arrays = {k: v for k, v in data.items() if not k.startswith("__")
              and isinstance(v, np.ndarray) and v.ndim == 2 and v.dtype.kind in "fiu"}
    if not arrays:
        raise LogError(f"{path}: no numeric 2-D array (a QUARC 'To File' block saves one)")
    out: dict[str, np.ndarray] = {}
    for role, ref in names.items():
        var, _, row = ref.rpartition(":")
        if not var:
            if len(arrays) > 1:
                raise LogError(f"{path}: column '{ref}' (for {role}) must name the array as "
                               f"VAR:ROW; the file holds {', '.join(arrays)}")
            var = next(iter(arrays))
        if var not in arrays:
            raise LogError(f"{path}: column '{ref}' (for {role}): no array '{var}' (arrays: "
                           f"{', '.join(arrays)})")
        try:
            k = int(row)
        except ValueError:
            raise LogError(f"{path}: column '{ref}' (for {role}) must be a row index of "
                           f"'{var}'") from None
        arr = arrays[var]
        if not 0 <= k < arr.shape[0]:
            raise LogError(f"{path}: column '{ref}' (for {role}): '{var}' has rows "
                           f"0..{arr.shape[0] - 1}")
        out[role] = arr[k].astype(float)
    return out


def _read_rrd(path: Path, lock: str | None, base: HeliParams) -> ExperimentLog:
    from twin.recording.replay import RecordingError, load_recording

    try:
        rec = load_recording(path)
    except RecordingError as exc:
        raise LogError(str(exc)) from None
    recorded_lock = rec.meta.get("lock")
    if lock is not None and recorded_lock is not None and lock != recorded_lock:
        raise LogError(f"{path}: recorded with --lock {recorded_lock}, but --lock {lock} "
                       "was given")
    lock = lock or recorded_lock
    u = rec.pair("/input/{ax}:u_sent")
    u = np.where(np.isfinite(u), u, rec.pair("/input/{ax}:u_d"))
    measured = rec.state("measured")
    n = rec.n
    # the last row of a stopped run may lack a command: keep the complete rows
    ok = np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(measured[:, :2]), axis=1)
    n = int(np.argmin(ok)) if not ok.all() else n
    names = {"time": "/loop:time_s", "Vp": "/input/pitch:u_sent", "Vy": "/input/yaw:u_sent",
             "theta": "/tracking/pitch:measured", "psi": "/tracking/yaw:measured"}
    period = float(rec.meta.get("control_period_s") or base.control_period)
    time = rec.time_s[:n]
    if not np.isfinite(time).all():
        time = np.arange(n) * period
    cols = {"time": time, "Vp": u[:n, 0], "Vy": u[:n, 1], "theta": measured[:n, 0],
            "psi": measured[:n, 1]}
    res = rec.plant().encoder_resolution
    quantum = np.array([float(r) for r in res]) if np.any(res > 0) else None
    rate0 = measured[0, 2:].copy() if n else np.zeros(2)
    if lock == "yaw":
        rate0[1] = 0.0
    elif lock == "pitch":
        rate0[0] = 0.0
    return _assemble(path, cols, names, lock, base, rate0=np.nan_to_num(rate0),
                     quantum=quantum, declared=set(cols))        # a recording is SI


def sign_hint(log: ExperimentLog, base: HeliParams) -> str | None:
    """A note when the pitch moves against the base's thrust sign (a log whose positive
    angle is the other way round), else None.

    The pitch's response to its own voltage has the sign of ``Kpp``: a log whose angle
    falls while Vp rises (correlation below -0.5 between Vp and the angle's change from
    its start) most likely counts the angle the other way.
    """
    if 0 not in log.measured_axes or log.lock == "pitch" or np.ptp(log.u[:, 0]) == 0:
        return None
    dy = log.y[:, 0] - log.y[0, 0]
    du = log.u[:, 0] - log.u[0, 0] if np.ptp(log.u[:, 0]) > 0 else log.u[:, 0]
    if np.ptp(dy) == 0 or not np.any(du):
        return None
    c = float(np.corrcoef(du, dy)[0, 1]) * np.sign(base.Kpp)
    if not c < -0.5:
        return None
    return (f"{log.path}: the pitch angle falls where Vp rises (correlation {c:.2f}); if the "
            "rig counts pitch the other way, flip it with --columns theta=-COLUMN")


def lock_hint(log: ExperimentLog) -> str | None:
    """A note when a log measures one axis and locks none, else None.

    The twin then lets the other axis turn in the fit and the score, driven by the rotors'
    torques and the couplings: right for a rig whose other axis was free (unit F's yaw
    pulse), but a rig whose other axis was locked (an AERO 2 pitch step) is then scored
    against a motion it never had. Only the user knows which; the note asks.
    """
    if log.lock is not None or len(log.measured_axes) != 1:
        return None
    axis, other = ("pitch", "yaw") if log.measured_axes == (0,) else ("yaw", "pitch")
    return (f"{log.path}: only the {axis} is measured and no axis is locked: the twin lets "
            f"its {other} turn freely; if the rig's {other} was locked, say --lock {other}")


def read_log(path: str | Path, base: HeliParams, *, columns: dict[str, str] | None = None,
             lock: str | None = None) -> ExperimentLog:
    """Read and check one log.

    Parameters
    ----------
    path
        ``.rrd``, ``.csv`` or ``.mat`` file.
    base
        The base parameter set (its voltage limits and time constants judge the log).
    columns
        Role -> column map (CSV: header names; MAT: row indices or ``VAR:ROW``). Required
        for CSV and MAT, where ``time`` and at least one angle must be mapped.
    lock
        The axis that was locked during the experiment (``.rrd`` logs record it).

    Raises
    ------
    LogError
        Naming the file and the column for every problem found.
    """
    path = Path(path)
    if lock is not None and lock not in LOCKS:
        raise LogError(f"lock must be one of {', '.join(LOCKS)}, got {lock!r}")
    if path.is_dir():
        raise LogError(f"{path}: is a folder, expected a log file (.rrd, .csv, .csv.gz or .mat)")
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if path.name.lower().endswith(".csv.gz"):
        suffix = ".csv"
    if suffix == ".rrd":
        if columns:
            raise LogError(f"{path}: --columns applies to CSV and MAT logs, not .rrd")
        return _read_rrd(path, lock, base)
    if suffix not in (".csv", ".mat"):
        raise LogError(f"{path}: unknown log format '{suffix}' (expected .rrd, .csv, .csv.gz "
                       "or .mat)")
    names = dict(columns or {})
    if "time" not in names:
        # an empty, header-only or unreadable log says so, not "map 'time'"
        _read_csv(path, {}) if suffix == ".csv" else _read_mat(path, {})
        raise LogError(f"{path}: --columns must map 'time' (e.g. --columns time=t,"
                       "Vp=pitch_voltage,theta=pitch_angle)")
    specs = {role: Column.parse(role, text) for role, text in names.items()}
    names = {role: c.name for role, c in specs.items()}
    cols = _read_csv(path, names) if suffix == ".csv" else _read_mat(path, names)
    lens = {len(v) for v in cols.values()}
    if len(lens) != 1:
        raise LogError(f"{path}: columns of unequal length {sorted(lens)}")
    cols = {role: v * specs[role].factor for role, v in cols.items()}
    _check_offsets(path, cols, specs)
    cols = {role: v + specs[role].offset for role, v in cols.items()}
    return _assemble(path, cols, names, lock, base, declared={
        role for role, c in specs.items() if c.unit is not None})
