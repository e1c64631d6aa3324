"""A rig's closed-loop log: calibrate's log plus the references the controller followed.

The angles, voltages and time come through calibrate's reader
(:func:`twin.calibration.logs.read_log`, the same ``--columns`` roles ``time, Vp, Vy, theta,
psi``, signs and units). ``--columns`` here also takes the references:

==================================  =======================================================
role                                what
==================================  =======================================================
``pitch_ref``, ``yaw_ref``          reference angles, rad (required for CSV and MAT; a
                                    missing one is 0)
``pitch_ref_rate``, ``yaw_ref_rate``  reference rates, rad/s (optional, else 0)
``pitch_ref_accel``,                reference accelerations, rad/s^2 (optional, else 0)
``yaw_ref_accel``
==================================  =======================================================

The references take the angles' units and frame shift (``pitch_ref=COLUMN:deg@OFFSET``,
``OFFSET`` in rad, as for ``theta``); an undeclared reference angle beyond its axis's range
in rad (pi/2 in pitch, five turns in yaw) is refused as degrees. A declared yaw reference may
turn any number of times (``yaw_ref=COLUMN:rad``: a rig on a slip ring), as calibrate takes a
declared yaw angle.

A ``.rrd`` recording of this project holds its references (``/tracking/<axis>:y_d`` and
their derivatives) and needs no map.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.calibration import logs as cal_logs
from twin.calibration.logs import Column, ExperimentLog, LogError
from twin.plant.params import HeliParams

__all__ = ["REFERENCE_ROLES", "ClosedLoopLog", "read_closed_loop_log", "split_columns"]

#: The extra ``--columns`` roles of validate, by kind (angle-like units: rad or deg).
REFERENCE_ROLES = ("pitch_ref", "yaw_ref", "pitch_ref_rate", "yaw_ref_rate",
                   "pitch_ref_accel", "yaw_ref_accel")


@dataclass
class ClosedLoopLog:
    """A closed-loop experiment of a rig.

    Attributes
    ----------
    log
        Calibrate's :class:`~twin.calibration.logs.ExperimentLog`: ``t``, applied voltages
        ``u`` (N, 2), measured angles ``y`` (N, 2), ``lock``, ``rate0``.
    y_d, yd_dot, yd_ddot
        (N, 2) reference angles, rates and accelerations [pitch, yaw], rad, rad/s, rad/s^2.
    """

    log: ExperimentLog
    y_d: np.ndarray
    yd_dot: np.ndarray
    yd_ddot: np.ndarray
    #: samples of the rig's take-off transition at the log's start (a recording of a run with
    #: ``--start-from rest`` says how many; 0 for CSV and MAT logs, whose reference is taken
    #: as followed whole)
    takeoff_samples: int = 0
    #: what recorded the log, for a recording of this project: ``rig`` (the HAL URI its run
    #: drove, ``sim:`` for the twin itself), ``params`` and ``controller`` (names); None for
    #: CSV and MAT logs
    recorded_by: dict[str, str] | None = None

    @property
    def recorded_by_twin(self) -> bool:
        """The log is the twin's own run (``heli2dof simulate`` on ``sim:``), not a rig's."""
        return bool(self.recorded_by) and str(self.recorded_by.get("rig", "")).startswith(
            "sim:")

    @property
    def path(self) -> Path:
        return Path(self.log.path)

    @property
    def n(self) -> int:
        return self.log.n

    @property
    def period(self) -> float:
        return self.log.period


def split_columns(spec: str | None) -> tuple[str | None, dict[str, str]]:
    """``--columns`` split into calibrate's part (a spec string) and the reference roles.

    Raises
    ------
    LogError
        A malformed reference entry, or a role given twice.
    """
    if not spec:
        return None, {}
    base, refs = [], {}
    for item in spec.split(","):
        role, sep, name = item.partition("=")
        role, name = role.strip(), name.strip()
        if role in REFERENCE_ROLES:
            if not name:
                raise LogError(f"--columns: entry {item!r} is not ROLE=COLUMN")
            if role in refs:
                raise LogError(f"--columns: role {role!r} given twice")
            Column.parse("theta", name)   # sign and an angle unit (rad, deg)
            refs[role] = name
        else:
            base.append(item)
    return ",".join(base) or None, refs


def _from_rrd(path: Path, log: ExperimentLog) -> tuple[np.ndarray, ...]:
    from twin.recording.replay import load_recording

    rec = load_recording(path)
    n = log.n
    out = []
    for key in ("/tracking/{ax}:y_d", "/rate/{ax}:y_d", "/reference/accel:{ax}"):
        arr = rec.pair(key)[:n]
        out.append(np.nan_to_num(arr))
    return tuple(out)


#: The reference angles' plausible peaks in rad (as calibrate's angles): beyond, an
#: undeclared column is in degrees.
_REF_LIMITS = {"pitch_ref": cal_logs.DEGREES_PITCH_RAD, "yaw_ref": cal_logs.DEGREES_YAW_RAD}


def _check_reference_units(path: Path, arrays: dict[str, np.ndarray],
                           specs: dict[str, Column]) -> None:
    """Refuse a reference angle beyond its axis's range in rad, as calibrate refuses an
    angle: a reference in degrees read as radians would run the law towards 30 rad. As
    calibrate's ``psi``, a yaw reference whose unit is declared may turn any number of times.

    Raises
    ------
    LogError
        Naming the column, its peak and the declaration to pass (``ROLE=COLUMN:deg``).
    """
    for role, limit in _REF_LIMITS.items():
        if role not in arrays or not len(arrays[role]):
            continue
        peak = float(np.max(np.abs(arrays[role])))
        if peak <= limit:
            continue
        spec = specs[role]
        if role == "yaw_ref" and spec.unit is not None:
            continue        # a slip ring's yaw may turn any number of times in its unit
        if spec.unit is not None:
            raise LogError(f"{path}: column '{spec.name}' ({role}) reaches {peak:.4g} rad in "
                           f"the declared unit, beyond {limit:.4g} rad: check the unit and "
                           "the column")
        raise LogError(f"{path}: column '{spec.name}' ({role}) reaches {peak:.4g}, beyond "
                       f"{limit:.4g} rad: it looks like degrees; declare the unit "
                       f"(--columns {role}=COLUMN:deg, as for the angles) or convert the log "
                       "to radians" + (" (a yaw reference in radians that turns more than "
                                       "five times, on a slip ring: declare it, --columns "
                                       "yaw_ref=COLUMN:rad)" if role == "yaw_ref" else ""))


def _recorded_by(meta: dict) -> dict[str, str]:
    """The rig, parameters and law named in a recording's run metadata."""
    plant = meta.get("plant")
    controller = meta.get("controller")
    return {"rig": str(meta.get("rig") or ""),
            "params": str(plant.get("name", "") if isinstance(plant, dict) else plant or ""),
            "controller": str(controller.get("name", "") if isinstance(controller, dict)
                              else controller or "")}


def read_closed_loop_log(path: str | Path, base: HeliParams, *,
                         columns: str | None = None) -> ClosedLoopLog:
    """Read and check a closed-loop log (``.rrd``, ``.csv``, ``.csv.gz`` or ``.mat``).

    Raises
    ------
    LogError
        Naming the file and the column of every problem (calibrate's checks, and a CSV or
        MAT log without ``pitch_ref`` or ``yaw_ref``).
    """
    path = Path(path)
    base_spec, refs = split_columns(columns)
    log = cal_logs.read_log(path, base, columns=cal_logs.parse_columns(base_spec))
    n = log.n
    if path.suffix.lower() == ".rrd":
        if refs:
            raise LogError(f"{path}: --columns applies to CSV and MAT logs, not .rrd")
        y_d, yd, ydd = _from_rrd(path, log)
        from twin.recording.replay import load_recording

        rec = load_recording(path)
        outcome = rec.outcome or {}
        takeoff = min(int(outcome.get("takeoff_steps") or 0), n)
        return ClosedLoopLog(log, y_d, yd, ydd, takeoff_samples=takeoff,
                             recorded_by=_recorded_by(rec.meta))
    if "pitch_ref" not in refs and "yaw_ref" not in refs:
        raise LogError(f"{path}: --columns must map the references the controller followed "
                       "(pitch_ref=COLUMN,yaw_ref=COLUMN)")
    specs = {role: Column.parse("theta", text) for role, text in refs.items()}
    names = {role: c.name for role, c in specs.items()}
    csv_log = path.name.lower().endswith((".csv", ".csv.gz"))   # as calibrate reads it
    reader = cal_logs._read_csv if csv_log else cal_logs._read_mat
    cols = reader(path, names)
    arrays = {}
    for role, values in cols.items():
        if len(values) != n:
            raise LogError(f"{path}: column '{names[role]}' ({role}) has {len(values)} "
                           f"samples, the log {n}")
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            raise LogError(f"{path}: column '{names[role]}' ({role}) holds NaN or Inf at "
                           f"sample {bad[0]} (of {n})")
        arrays[role] = values * specs[role].factor
        if role in _REF_LIMITS:
            arrays[role] = arrays[role] + specs[role].offset   # the angle's frame shift
    _check_reference_units(path, arrays, specs)

    def pair(stem: str) -> np.ndarray:
        return np.column_stack([arrays.get(f"{ax}{stem}", np.zeros(n))
                                for ax in ("pitch", "yaw")])

    return ClosedLoopLog(log, pair("_ref"), pair("_ref_rate"), pair("_ref_accel"))
