"""Fit the twin's parameters to logs by output error, with an identifiability analysis.

The fit simulates every log on the twin's own model (:class:`~.simulate.LogSimulator`)
and minimises the normalised angle error with ``scipy.optimize.least_squares`` (trust
region reflective, box bounds). The Jacobian is a forward difference whose perturbed
parameter sets run in one batched ``mujoco.rollout`` call per log (on a physical base, the
whole logs' first refit runs its columns and their base point at half the twin's physics
steps, its residual at the twin's own: :class:`_Problem`).

Residual
    For each log and measured axis, ``(y_sim - y) / ||y - mean(y)||``: the objective is
    then the sum over axes of ``(1 - fit/100)^2``. The encoder's quantisation is treated as
    what it is, a uniform error of variance q^2/12 on every sample (q the log's quantum):
    unbiased for a signal that crosses many counts, and a floor under the noise variance
    that the confidence intervals use. (A dead zone of +-q/2 instead would make the
    objective flat wherever the simulation stays within a count, and the fit arbitrary
    there.)

Identifiability (what the log can determine)
    1. Structural: parameters of a locked or unmeasured axis, of a channel whose voltage
       stays zero, and the falling-line backlash offset of a channel that never falls are
       not fitted. The moving mass ``m`` and ``g`` are never fitted, and the inertias
       ``Jp``, ``Jy`` only with ``--fit``: angles driven by voltages determine each axis'
       equation only up to a torque scale, which these references (a scale, CAD, a
       pendulum test) fix.
    2. Numerical: at the fitted point, the columns of the Jacobian scaled to unit norm
       (the normalised sensitivities of Brun et al. 2001, *Water Resour. Res.* 37(4)) are
       tested for collinearity. While the collinearity index ``1 / sigma_min`` exceeds
       :data:`COLLINEARITY_MAX`, the null direction's members are tied: the one a lab can
       measure most easily (:data:`HOLD_ORDER`) is held at its base value and the fit is
       repeated. If the held one is a reference (an inertia: the axis' torque scale,
       :data:`REFERENCES`), the others count as identified relative to it; otherwise they
       stay fitted but are *not* reported as identified (their values hold only together
       with the held one).
    3. Determination (:mod:`~.uncertainty`): every fitted parameter gets a budget, the
       95 % half-width at the logs' effective sample size, plus how far it moves when each
       held value is moved by 25 % and the fit repeated, plus the distance to the mirror
       solution of the pitch torque scale (:func:`_mirror`) where that fits as well, plus
       the remaining step. Only a parameter whose budget is under
       :data:`~.uncertainty.BUDGET_MAX` is reported identified (a collinear group's
       members share its spread through the covariance).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from twin.calibration.initial import equation_error_start
from twin.calibration.logs import ExperimentLog
from twin.calibration.simulate import LogSimulator
from twin.calibration.uncertainty import HELD_UNCERTAINTY, Determination, determine
from twin.plant.params import HeliParams

__all__ = ["FITTABLE", "HOLD_ORDER", "COLLINEARITY_MAX", "SEED_MAX", "FitResult", "Tie",
           "candidate_parameters", "check_seed", "fit_logs", "fit_percent", "bounds_for"]

log = logging.getLogger(__name__)

#: Parameters calibrate may fit (the plant and backlash fields of HeliParams).
FITTABLE: tuple[str, ...] = ("Jp", "Dp", "Kpp", "Kpy", "L", "h", "coulomb_pitch",
                             "Jy", "Dy", "Kyp", "Kyy", "coulomb_yaw",
                             "kappa", "B1", "B2", "m")
#: Parameters calibrate may fit on a ``physical`` base: the beam, the rotors and the
#: frictions (its ``K`` are the controllers' nominal gains, not part of the plant).
PHYSICAL_FITTABLE: tuple[str, ...] = (
    "Jp", "Dp", "L", "h", "coulomb_pitch", "Jy", "Dy", "coulomb_yaw",
    "beam_ixx", "beam_iyy", "beam_izz",
    "motor_gain_pitch", "motor_emf_pitch", "rotor_inertia_pitch", "thrust_pitch", "drag_pitch",
    "motor_gain_yaw", "motor_emf_yaw", "rotor_inertia_yaw", "thrust_yaw", "drag_yaw",
    "rotor_arm_pitch", "rotor_arm_yaw", "kappa", "B1", "B2", "m",
    "beam_drag_pitch", "beam_drag_yaw", "thrust_reverse_pitch", "thrust_reverse_yaw",
    "beam_tilt", "pitch_spring", "pitch_spring_from")
#: Which member of an unidentifiable combination is held at its base value, first first:
#: the ones a lab measures independently (mass on a scale, inertias from CAD, the gear's
#: slope, the arm length with a ruler) before the ones only a log shows.
HOLD_ORDER: tuple[str, ...] = ("m", "Jp", "Jy", "beam_iyy", "beam_izz", "beam_ixx",
                               "rotor_arm_pitch", "rotor_arm_yaw", "kappa",
                               "motor_emf_pitch", "motor_emf_yaw", "motor_gain_pitch",
                               "motor_gain_yaw", "L", "B1", "B2", "Kpy", "Kyp",
                               "rotor_inertia_pitch", "rotor_inertia_yaw", "drag_pitch",
                               "drag_yaw", "beam_tilt", "h", "Kpp", "Kyy",
                               "thrust_reverse_pitch",
                               "thrust_reverse_yaw", "thrust_pitch", "thrust_yaw",
                               "beam_drag_pitch", "beam_drag_yaw", "pitch_spring_from",
                               "pitch_spring", "Dp", "Dy", "coulomb_pitch", "coulomb_yaw")
#: Reference parameters: a lab measures them (the mass on a scale, the inertias from CAD or
#: a pendulum test). Angles driven by voltages fix each axis' equation only up to a torque
#: scale; holding the axis' inertia at its base value sets that scale, and the parameters
#: tied to a reference alone count as identified *relative to it*.
REFERENCES = frozenset({"m", "Jp", "Jy", "beam_iyy", "beam_izz"})
#: Largest collinearity index accepted among fitted parameters (Brun et al. 2001 call a
#: set poorly identifiable from 10-15).
COLLINEARITY_MAX = 10.0
#: Members of a null direction: |component| at least this fraction of the largest.
TIE_SHARE = 0.2
#: A hold whose refit costs this much more than before it is undone.
SPOIL_FACTOR = 2.0
#: Candidates to hold: |component| at least this fraction of the largest.
HOLD_SHARE = 0.7
#: Relative move of a parameter by which its excitation is judged (:func:`_excitation`).
EXCITATION_STEP = 0.1
#: A parameter whose move by :data:`EXCITATION_STEP` of its value changes no log axis's fit
#: by this much (per cent) is "not excited". An absolute test of what the parameter does
#: to the fit: a relative one (its sensitivity against the largest) calls a parameter dead
#: whenever another one is huge (a 10 s tail-rotor pulse next to a pitch gain).
EXCITATION_MIN_FIT = 0.01
#: A value under this fraction of its search box counts as a term the base lacks: its
#: excitation and its held uncertainty are taken from the box, not from the value.
ABSENT = 0.01
#: A held value whose move by its uncertainty changes no log axis's fit by this much (per
#: cent) cannot bias the fitted ones: it is left out of the budgets.
HELD_MIN_FIT = 1e-3
#: Evaluation budget of each refit with a held value moved (the held-value shifts).
HELD_REFIT_NFEV = 6
#: Relative forward-difference step in the scaled parameters.
FD_STEP = 1e-3
#: Residual rows a fit keeps for the parameter sets it simulated (:class:`_Residuals`):
#: enough for a whole Jacobian's columns on a physical base (the budgets take the last
#: refit's columns again, and each refit starts where the one before it stopped).
RESIDUALS_KEPT = 64
#: Largest seed of the starting points: numpy takes any integer >= 0, but a seed is a value
#: a lab writes down and passes on, so it must fit the signed 64-bit integer of TOML and of
#: most JSON readers.
SEED_MAX = 2**63 - 1

_PITCH = {"Jp", "Dp", "Kpp", "Kpy", "L", "h", "coulomb_pitch", "beam_iyy", "thrust_pitch",
          "beam_drag_pitch", "beam_tilt", "pitch_spring", "pitch_spring_from"}
_YAW = {"Jy", "Dy", "Kyp", "Kyy", "coulomb_yaw", "beam_izz", "thrust_yaw", "beam_drag_yaw"}
#: The rotor parameters of each voltage channel (physical structure).
_ROTOR = {ch: tuple(f"{k}_{ch}" for k in ("motor_gain", "motor_emf", "rotor_inertia",
                                           "thrust", "drag", "rotor_arm", "thrust_reverse"))
          for ch in ("pitch", "yaw")}
#: Search boxes of the physical structure's terms a base may lack (value 0 or 1): the
#: beam's quadratic air drag (N m s^2/rad^2), the reverse/forward thrust ratio and the
#: one-sided pitch spring's stiffness (N m/rad; unit D's joint fit: 0.040).
_ABSOLUTE_BOX = {"beam_drag_pitch": (0.0, 0.05), "beam_drag_yaw": (0.0, 0.05),
                 "thrust_reverse_pitch": (0.3, 3.0), "thrust_reverse_yaw": (0.3, 3.0),
                 "pitch_spring": (0.0, 0.1)}
#: Half-width of the physical structure's box of L, m: the centre of mass may lie behind
#: the pitch axis (L < 0) there, as on unit F (the rest tilted from the principal axes).
PHYSICAL_L_BOX = 0.005


def _references(base: HeliParams) -> frozenset[str]:
    """The gauges of ``base``'s structure: on a physical base the beam's inertias (its
    hinges' ``Jp``, ``Jy`` are the small remainder that sets the cos^2 modulation)."""
    if getattr(base, "physical", False):
        return frozenset({"m", "beam_iyy", "beam_izz"})
    return REFERENCES


def _gauge(name: str, base: HeliParams) -> bool:
    """A hold of ``name`` sets a torque scale of ``base``'s structure, so the tie rounds keep
    it whatever it costs (:func:`_references`; on a physical base Jy is no gauge: a
    preset's Jy far off spoils the fit, and that hold is undone)."""
    return name in _references(base)


def fittable(base: HeliParams) -> tuple[str, ...]:
    """The parameters calibrate may fit on ``base``'s plant structure."""
    return PHYSICAL_FITTABLE if getattr(base, "physical", False) else FITTABLE


@dataclass(frozen=True)
class Tie:
    """An unidentifiable combination: ``held`` is kept at base; ``with_`` absorb it."""

    held: str
    with_: tuple[str, ...]
    reason: str
    kept: bool = False     #: holding spoilt the fit: all members stay fitted, unidentified

    @property
    def reference(self) -> bool:
        """The held parameter is a measured reference (:data:`REFERENCES`)."""
        return self.held in REFERENCES

    def describe(self) -> str:
        """One line for the report."""
        if self.kept:
            return (f"{', '.join((self.held, *self.with_))} correlated ({self.reason}); "
                    f"holding {self.held} at base spoils the fit, so all stay fitted, and "
                    "only a member whose budget passes counts as identified")
        if not self.with_:
            return f"{self.held} held at base: {self.reason}"
        if self.reference:
            return (f"{self.held} held at base as the reference scale; {', '.join(self.with_)} "
                    f"are identified relative to it ({self.reason})")
        return (f"{self.held} held at base; {', '.join(self.with_)} fitted relative to it "
                f"({self.reason}); its possible error enters their budgets")


@dataclass
class FitResult:
    """Outcome of :func:`fit_logs`."""

    params: HeliParams
    base: HeliParams
    names: tuple[str, ...]             #: candidate parameters (fitted or held)
    fitted: tuple[str, ...]            #: parameters the optimiser moved
    identified: tuple[str, ...]        #: fitted and determined by the logs on their own
    ties: list[Tie]
    structural: dict[str, str]         #: parameters left out by structure, with the reason
    ci95: dict[str, tuple[float, float]]
    correlation: np.ndarray            #: among ``fitted``
    collinearity_index: float
    cost: float
    starts: int
    #: parameter sets simulated, the budgets' included (a set the fit had simulated in the
    #: same place already is not simulated again: :class:`_Residuals`)
    nfev: int
    wall_s: float
    log_notes: list[str] = field(default_factory=list)
    determination: Determination | None = None   #: the budgets that decide ``identified``


def bounds_for(name: str, base: HeliParams) -> tuple[float, float]:
    """Search box of parameter ``name`` around the base value (SI units)."""
    b = float(getattr(base, name))
    vref = float(np.min(np.where(np.isfinite(base.voltage_limits), base.voltage_limits, 24.0)))
    if name == "h":
        hmax = max(4 * abs(b), base.L, 0.02)
        return -hmax, hmax
    if name in ("coulomb_pitch", "coulomb_yaw"):
        gain = abs(base.Kpp) if name == "coulomb_pitch" else abs(base.Kyy)
        return 0.0, max(4 * b, 0.5 * gain * vref)
    if name in ("Kpy", "Kyp"):
        return -4 * abs(b), 4 * abs(b)
    if name in _ABSOLUTE_BOX:
        lo, hi = _ABSOLUTE_BOX[name]
        return min(lo, b), max(hi, b)
    if name == "L" and getattr(base, "physical", False):
        half = max(4 * abs(b), PHYSICAL_L_BOX)
        return -half, half
    if name == "L":
        # down to nearly 0: an encoder zeroed where a pendulum rig hung reads its rest as
        # level, which the twin reproduces with the mass (almost) straight below the axis
        return b / 1000, 4 * b
    if name == "pitch_spring_from":
        # where the one-sided spring starts: anywhere in the pitch travel
        return base.pitch_min, base.pitch_max
    if name == "beam_tilt":
        # the beam's principal axes from its frame: unit F's free swing wants 0.155 rad
        return -0.5, 0.5
    if name in ("B1", "B2"):
        lo, hi = sorted((b / 10, b * 10))
        return lo, hi
    if name in ("Dp", "Dy"):
        # a preset's damping is often far off a real rig's (the AERO's yaw spin-down wants a
        # fifteenth of the paper's Dy, its friction being mostly Coulomb)
        return b / 25, 4 * b
    if name in ("Jp", "Jy") and getattr(base, "physical", False):
        # the hinge's extra inertia beside the beam's: the base may hold only a floor
        scale = base.beam_iyy if name == "Jp" else base.beam_izz
        return b / 4, max(4 * b, 0.5 * scale)
    lo, hi = sorted((b / 4, b * 4))
    return lo, hi


def _at_floor(name: str, base: HeliParams) -> bool:
    """``name`` is a term ``base`` lacks at the floor of a one-sided search box (lower
    bound 0, value under :data:`ABSENT` of the box): holding it there drops the term."""
    lo, hi = bounds_for(name, base)
    return lo == 0.0 and abs(float(getattr(base, name))) <= ABSENT * hi


#: The dissipative terms: a present one held at a base value far off binds the floor terms
#: of its group, which can only add to it (:func:`_held_of`).
_DISSIPATION = frozenset({"Dp", "Dy", "coulomb_pitch", "coulomb_yaw", "beam_drag_pitch",
                          "beam_drag_yaw"})


def _held_of(members: Sequence[str], top: Sequence[str], refs: Sequence[str],
             grad: Mapping[str, float], base: HeliParams) -> str:
    """Which member of a collinear group a tie round holds at its base value.

    A reference among ``members`` (the gauge) first, else the first of ``top`` (the members
    the others can best stand in for) in :data:`HOLD_ORDER`. On a physical base, a term the
    base lacks at the floor of its one-sided box (a Coulomb friction or an air drag at 0:
    :func:`_at_floor`) is held there before a present dissipation (:data:`_DISSIPATION`):
    held, it drops out, while a preset's damping held far off binds partners that can only
    add to it (docs/calibration.md, section 9, "Held-out checks of the published file"). In
    place of any other term (a motor's scale), a floor term is held only if the residual does
    not ask for it (``grad``, the cost's gradient d(0.5 |r|^2)/dx at the tested point, not
    negative): one it asks for stands for an effect no other member makes, and held at 0 it
    leaves the fit (unit D's 8 V step: the beam's air drag in place of the motor's gain,
    53.7 % instead of 66.2 % on its first half; section 9, "The single-log recipe on unit
    D")."""
    def first(pool: Sequence[str]) -> str:
        return min(pool, key=lambda n: HOLD_ORDER.index(n) if n in HOLD_ORDER
                   else len(HOLD_ORDER))

    held = first(refs or top)
    floor = [n for n in members if _at_floor(n, base)]
    if held not in _DISSIPATION:
        floor = [n for n in floor if grad[n] >= 0.0]
    if floor and not refs and not _at_floor(held, base) and getattr(base, "physical", False):
        held = first(floor)
    return held


def _varies(u: np.ndarray) -> bool:
    return bool(np.ptp(u) > 1e-9 or np.any(u != 0.0))


def _still_rotors(logs: Sequence[ExperimentLog]) -> frozenset[str]:
    """The rotor parameters of each channel whose voltage is zero in every one of ``logs``
    (on a start window: a rotor switched on after it)."""
    return frozenset(n for i, ch in enumerate(("pitch", "yaw"))
                     if not any(_varies(lg.u[:, i]) for lg in logs) for n in _ROTOR[ch])


def candidate_parameters(logs: Sequence[ExperimentLog], base: HeliParams, *,
                         backlash: bool) -> tuple[list[str], dict[str, str]]:
    """Parameters the logs can excite by structure, and the others with a reason."""
    if getattr(base, "physical", False):
        return _physical_candidates(logs, base, backlash=backlash)
    pitch_seen = any(0 in lg.measured_axes and lg.lock != "pitch" for lg in logs)
    yaw_seen = any(1 in lg.measured_axes and lg.lock != "yaw" for lg in logs)
    vp = any(_varies(lg.u[:, 0]) for lg in logs)
    vy = any(_varies(lg.u[:, 1]) for lg in logs)
    falls = any(np.any(np.diff(lg.u[:, c]) < 0) for lg in logs for c in range(2))
    out: dict[str, str] = {
        "m": "torque scale: angles driven by voltages fix the equations only up to a common "
             "factor; the weighed mass sets it",
        "Jp": "reference of the pitch torque scale: the logs fix the pitch constants "
              "relative to it (take it from CAD or a pendulum test; --fit Jp to fit it)",
        "Jy": "reference of the yaw torque scale: the logs fix the yaw constants relative "
              "to it (take it from CAD or a pendulum test; --fit Jy to fit it)"}
    for name in FITTABLE:
        if name in out:
            continue
        if name in _PITCH and not pitch_seen:
            out[name] = "no log moves and measures pitch"
        elif name in _YAW and not yaw_seen:
            out[name] = "no log moves and measures yaw"
        elif name in ("Kpp", "Kyp") and not vp:
            out[name] = "Vp is zero in every log"
        elif name in ("Kpy", "Kyy") and not vy:
            out[name] = "Vy is zero in every log"
        elif name in ("kappa", "B1", "B2") and not backlash:
            out[name] = "backlash is off"
        elif name == "B2" and not falls:
            out[name] = "no voltage ever falls: the lower backlash line is never used"
    return [n for n in FITTABLE if n not in out], out


def _physical_candidates(logs: Sequence[ExperimentLog], base: HeliParams, *,
                         backlash: bool) -> tuple[list[str], dict[str, str]]:
    """:func:`candidate_parameters` on a ``physical`` base.

    Held by structure: the mass (torque scale); the beam's inertias about the pitch axis
    and about its normal (each axis' torque scale: the references, from CAD or a pendulum
    test); ``Jp`` beside ``beam_iyy`` (only their sum enters pitch) and ``beam_ixx`` (only
    ``Jy + beam_ixx`` and ``beam_izz - beam_ixx`` enter yaw); the rotor arms (only arm x
    thrust coefficient enters); each motor's back-EMF constant where no log measures that
    rotor's speed (the rotor-speed scale: ``w -> s w`` with ``I -> I/s``, ``Ke -> Ke/s``,
    ``kQ, kT -> /s^2`` leaves every angle unchanged); everything of a rotor whose voltage
    is zero in every log."""
    pitch_seen = any(0 in lg.measured_axes and lg.lock != "pitch" for lg in logs)
    yaw_seen = any(1 in lg.measured_axes and lg.lock != "yaw" for lg in logs)
    falls = any(np.any(np.diff(lg.u[:, c]) < 0) for lg in logs for c in range(2))
    out: dict[str, str] = {
        "m": "torque scale: angles driven by voltages fix the equations only up to a common "
             "factor; the weighed mass sets it",
        "beam_iyy": "reference of the pitch torque scale (the beam's inertia about the pitch "
                    "axis: CAD or a pendulum test; --fit beam_iyy to fit it)",
        "beam_izz": "reference of the yaw torque scale (the beam's inertia about its normal: "
                    "CAD; --fit beam_izz to fit it)",
        "Jp": "only Jp + beam_iyy enters the pitch motion (beam_iyy is the reference)",
        "beam_ixx": "only Jy + beam_ixx and beam_izz - beam_ixx enter the yaw motion",
        "rotor_arm_pitch": "only arm x thrust coefficient enters (measure the arm)",
        "rotor_arm_yaw": "only arm x thrust coefficient enters (measure the arm)",
    }
    for ch, i in (("pitch", 0), ("yaw", 1)):
        driven = any(_varies(lg.u[:, i]) for lg in logs)
        spun = any(i in lg.measured_speeds for lg in logs)
        for n in _ROTOR[ch]:
            if n in out:
                continue
            if not driven and not spun:
                out[n] = f"V{'p' if ch == 'pitch' else 'y'} is zero in every log (rotor still)"
            elif n == f"motor_emf_{ch}" and not spun:
                out[n] = ("rotor-speed scale: no log measures this rotor's speed (--columns "
                          f"w{'p' if ch == 'pitch' else 'y'}=COL), and angles cannot tell w "
                          "from s w (with I/s, Ke/s, kT/s^2, kQ/s^2)")
    top = max((float(np.nanmax(lg.y[:, 0])) for lg in logs
               if 0 in lg.measured_axes and lg.lock != "pitch"), default=-math.inf)
    for name in PHYSICAL_FITTABLE:
        if name in out:
            continue
        if name in _PITCH and not pitch_seen:
            out[name] = "no log moves and measures pitch"
        elif name in _YAW and not yaw_seen:
            out[name] = "no log moves and measures yaw"
        elif name.startswith("pitch_spring") and base.pitch_spring == 0.0:
            out[name] = ("the base has no pitch spring (pitch_spring = 0): a base with one, "
                         "or --fit pitch_spring,pitch_spring_from, fits it")
        elif name.startswith("pitch_spring") and top <= base.pitch_spring_from:
            out[name] = (f"no log's pitch rises above pitch_spring_from = "
                         f"{base.pitch_spring_from:.3g} rad, where the one-sided spring starts")
        elif name in ("kappa", "B1", "B2") and not backlash:
            out[name] = "backlash is off"
        elif name in ("kappa", "B1", "B2") and not any(_varies(lg.u) for lg in logs):
            out[name] = "every voltage is zero: the gear never moves"
        elif name == "B2" and not falls:
            out[name] = "no voltage ever falls: the lower backlash line is never used"
    return [n for n in PHYSICAL_FITTABLE if n not in out], out


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``, NaN for a constant or empty ``y``."""
    if len(y) < 2:
        return math.nan
    den = float(np.linalg.norm(y - np.mean(y)))
    return math.nan if den == 0.0 else 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den)


class _Problem:
    """Residuals and batched Jacobians of a set of logs over a chosen parameter vector."""

    def __init__(self, logs: Sequence[ExperimentLog], base: HeliParams, backlash: bool,
                 names: Sequence[str], fixed: HeliParams, substeps: int | None = None,
                 jac_substeps: int | None = None, residuals: _Residuals | None = None) -> None:
        self.logs = list(logs)
        #: the fit's kept residual rows (shared by its problems; None: simulate every set)
        self.residuals = residuals
        self._where = (tuple(id(lg) for lg in self.logs), bool(backlash))
        self.sims = [LogSimulator(lg, backlash=backlash, substeps=substeps)
                     for lg in self.logs]
        #: the Jacobian's own simulators, ``jac_substeps`` physics steps per sample (its
        #: columns and their base point at a coarser step; None: those of the residual)
        self.jac_sims = None if jac_substeps is None or jac_substeps == substeps else [
            LogSimulator(lg, backlash=backlash, substeps=jac_substeps) for lg in self.logs]
        self.names = list(names)
        self.fixed = fixed
        self.scale = _scale(self.names, base)
        lo_hi = np.array([bounds_for(n, base) for n in self.names]).reshape(-1, 2)
        self.lo, self.hi = lo_hi[:, 0] / self.scale, lo_hi[:, 1] / self.scale
        self.nfev = 0
        self._cache: tuple[bytes, np.ndarray] | None = None
        self._jac_cache: tuple[bytes, np.ndarray] | None = None
        self.weights = []
        for lg in self.logs:
            w: dict[int | tuple[str, int], float] = {}
            for ax in lg.measured_axes:
                y = lg.y[:, ax]
                w[ax] = 1.0 / max(float(np.linalg.norm(y - y.mean())), 1e-12)
            for i in lg.measured_speeds:          # a tachometer's rotor speed
                y = lg.w[:, i]
                w[("w", i)] = 1.0 / max(float(np.linalg.norm(y - y.mean())), 1e-12)
            self.weights.append(w)

    def x_of(self, params: HeliParams) -> np.ndarray:
        """The scaled parameter vector of ``params``."""
        return np.array([float(getattr(params, n)) for n in self.names]) / self.scale

    def params_at(self, x: np.ndarray) -> HeliParams:
        values = {n: float(v) for n, v in zip(self.names, x * self.scale, strict=True)}
        return self.fixed.replace(**values)

    def _residual_of(self, i: int, sim: np.ndarray, speeds: np.ndarray | None) -> np.ndarray:
        lg = self.logs[i]
        parts = []
        for ax, w in self.weights[i].items():
            if isinstance(ax, tuple):
                parts.append(w * (speeds[:, ax[1]] - lg.w[:, ax[1]]))
            else:
                parts.append(w * (sim[:, ax] - lg.y[:, ax]))
        return np.concatenate(parts)

    def residual_batch(self, xs: Sequence[np.ndarray],
                       sims: Sequence[LogSimulator] | None = None) -> np.ndarray:
        """(K, R) residuals of K scaled parameter vectors (one rollout call per log, on
        ``sims``, default :attr:`sims`). With :attr:`residuals`, a set this fit already
        simulated in the same place is not simulated again (:class:`_Residuals`)."""
        params = []
        for x in xs:
            try:
                params.append(self.params_at(x))
            except ValueError:          # a perturbation across a rule (e.g. B1 > 0)
                params.append(None)
        ok = [p for p in params if p is not None]
        sims = sims or self.sims
        kept = self.residuals
        where = (*self._where, sims[0].substeps)       # the logs and their physics step
        keys = [] if kept is None or not ok else kept.keys(where, ok)
        res = [None if kept is None else kept.get(k) for k in keys] or [None] * len(ok)
        todo = [j for j, r in enumerate(res) if r is None]
        if todo and keys:
            # the batch's set 0 as before: its ``stat`` is every set's (LogSimulator)
            todo = sorted({0, *todo})
        if todo:
            rows = []
            run = [ok[j] for j in todo]
            for i, sim in enumerate(sims):
                out = sim.run(run)
                sp = sim.speeds
                rows.append([self._residual_of(i, o, None if sp is None else sp[j])
                             for j, o in enumerate(out)])
            self.nfev += len(run)
            for n, j in enumerate(todo):
                res[j] = np.concatenate([r[n] for r in rows])
                if keys:
                    kept.put(keys[j], res[j])
        it = iter(res)
        return np.stack([next(it) if p is not None else np.full(len(res[0]), np.nan)
                         for p in params])

    def fun(self, x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        r = self.residual_batch([x])[0]
        self._cache = (key, r)
        return r

    def jac(self, x: np.ndarray) -> np.ndarray:
        """Forward differences, all columns in one batch. With :attr:`jac_sims` the columns
        and their base point run at the coarser step (half the physics of the columns; the
        residual itself stays at the twin's step), in one batch too. The last one is kept
        (:meth:`LogFit.hold_unexcited` hands its problem to the refit)."""
        key = x.tobytes()
        if self._jac_cache is not None and self._jac_cache[0] == key:
            return self._jac_cache[1].copy()
        steps = FD_STEP * np.maximum(np.abs(x), 0.1)
        xs = []
        for j, h in enumerate(steps):
            xj = x.copy()
            # step inward at the upper bound so the perturbed point stays feasible
            xj[j] = x[j] + h if x[j] + h <= self.hi[j] else x[j] - h
            xs.append(xj)
        rs = None
        if self.jac_sims is not None:
            both = self.residual_batch([x, *xs], self.jac_sims)
            r0, rs = both[0], both[1:]
            if not np.isfinite(r0).all():       # the coarse step fails where the twin's not
                rs = None
        if rs is None:
            r0 = self.fun(x)
            rs = self.residual_batch(xs)
        jac = np.empty((len(r0), len(x)))
        for j, xj in enumerate(xs):
            d = xj[j] - x[j]
            jac[:, j] = (rs[j] - r0) / d if np.isfinite(rs[j]).all() else 0.0
        self._jac_cache = (key, jac.copy())
        return jac

    def solve(self, x0: np.ndarray, max_nfev: int) -> _Solution:
        """``least_squares`` from ``x0`` within ``max_nfev`` evaluations.

        scipy computes a Jacobian at every point it accepts, the last one included, and
        then stops at the budget; that last Jacobian is only read if the caller reads
        ``sol.jac`` (a tie round does, the first of two refits or a start that loses does
        not), so it is computed then: the same floats (the same point and problem), and
        no simulation where it is not read. ``grad`` and ``optimality`` are then NaN."""
        x0 = np.clip(x0, self.lo, self.hi)
        calls, m, left = [0], [0], [False]

        def fun(x: np.ndarray) -> np.ndarray:
            calls[0] += 1
            r = self.fun(x)
            m[0] = len(r)
            return r

        def jac(x: np.ndarray) -> np.ndarray:
            # scipy's evaluations are at least these calls (it skips a repeated point),
            # so at the budget it stops after this Jacobian, whatever it holds
            left[0] = calls[0] >= max_nfev
            return np.full((m[0], len(x)), np.nan) if left[0] else self.jac(x)

        sol = _Solution(least_squares(fun, x0, jac=jac, bounds=(self.lo, self.hi),
                                      method="trf", x_scale="jac", max_nfev=max_nfev,
                                      ftol=1e-9, xtol=1e-9, gtol=1e-9))
        if left[0]:
            sol["jac"] = None
        sol["problem"] = self
        return sol


class _Solution(OptimizeResult):
    """scipy's result of :meth:`_Problem.solve`; ``jac`` at ``x`` is computed on its
    problem when first read if the solve left it (its budget ended at that point)."""

    @property
    def jac(self) -> np.ndarray:
        j = self.get("jac")
        if j is None:
            j = self["jac"] = self["problem"].jac(self["x"])
        return j


#: Kept residual rows: key (where, the batch's set 0, the set) -> residual
_RowKey = tuple


class _Residuals:
    """Residual rows of the parameter sets a fit simulated, the last
    :data:`RESIDUALS_KEPT`, shared by its problems: a set simulated again on the same logs
    at the same physics step (a refit's start where the last one stopped, the budgets'
    Jacobian columns that the last refit computed) is taken from here, and
    :attr:`simulated` counts the sets simulated.

    A row is kept with the batch's set 0, whose model ``stat`` (the solver's scale) every
    set of a physical batch shares (:meth:`~.simulate.LogSimulator._physical_batch`): it is
    reused only from a batch with the same set 0, so that it is the very row a new
    simulation would give."""

    def __init__(self, kept: int = RESIDUALS_KEPT) -> None:
        self.kept = int(kept)
        self.simulated = 0
        self.hits = 0
        self._rows: OrderedDict[_RowKey, np.ndarray] = OrderedDict()

    @staticmethod
    def params_key(params: HeliParams) -> tuple:
        """Every field of ``params``, floats by their bits (-0.0 is not 0.0)."""
        return tuple(v.hex() if isinstance(v, float) else v
                     for v in (getattr(params, f.name) for f in dataclasses.fields(params)))

    def keys(self, where: tuple, params: Sequence[HeliParams]) -> list[_RowKey]:
        """The keys of ``params`` simulated in one batch on ``where``'s logs."""
        own = [self.params_key(p) for p in params]
        return [(where, own[0], k) for k in own]

    def get(self, key: _RowKey) -> np.ndarray | None:
        row = self._rows.get(key)
        if row is not None:
            self._rows.move_to_end(key)
            self.hits += 1
        return row

    def put(self, key: _RowKey, row: np.ndarray) -> None:
        self.simulated += 1
        row.flags.writeable = False
        self._rows[key] = row
        self._rows.move_to_end(key)
        while len(self._rows) > self.kept:
            self._rows.popitem(last=False)


def check_seed(seed: object) -> int:
    """``seed`` as the seed of the starting points: an integer in ``[0, SEED_MAX]``.

    Raises
    ------
    TypeError
        If ``seed`` is not an integer (a float, a string or a bool).
    ValueError
        If it is negative or above :data:`SEED_MAX`.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {seed!r} ({type(seed).__name__})")
    if not 0 <= int(seed) <= SEED_MAX:
        raise ValueError(f"seed must be an integer in 0..{SEED_MAX} (2**63 - 1), got {seed}")
    return int(seed)


def _starts(problem: _Problem, x_base: np.ndarray, n: int,
            rng: np.random.Generator) -> list[np.ndarray]:
    """The base point and ``n - 1`` seeded draws in the box (log-uniform where positive)."""
    out = [x_base.copy()]
    for _ in range(n - 1):
        x = np.empty_like(x_base)
        for j, (lo, hi) in enumerate(zip(problem.lo, problem.hi, strict=True)):
            if lo > 0:
                x[j] = math.exp(rng.uniform(math.log(lo), math.log(hi)))
            elif hi < 0:
                x[j] = -math.exp(rng.uniform(math.log(-hi), math.log(-lo)))
            else:
                x[j] = rng.uniform(lo, hi)
        out.append(x)
    return out


def _excitation(jac: np.ndarray, segments: Sequence[slice], steps: np.ndarray) -> np.ndarray:
    """How much each parameter can change the fit: per column of ``jac`` (the residual's
    Jacobian in scaled parameters), the largest change in any log axis's fit, per cent,
    when the parameter moves by ``steps`` (scaled units) to first order.

    The residual of a log's axis is normalised by ``||y - mean(y)||``, so the norm of its
    change is (an upper bound of) the change of that axis' fit / 100."""
    out = np.zeros(jac.shape[1])
    for seg in segments:
        out = np.maximum(out, 100.0 * np.linalg.norm(jac[seg], axis=0) * np.abs(steps))
    return out


def _scale(names: Sequence[str], base: HeliParams) -> np.ndarray:
    """Physical = scaled * scale, per parameter."""
    return np.array([max(abs(float(getattr(base, n))), bounds_for(n, base)[1]) for n in names])


def _segments(logs: Sequence[ExperimentLog]) -> list[slice]:
    """Slices of the residual that are one log's measured axis each (as :class:`_Problem`
    stacks them)."""
    out, start = [], 0
    for lg in logs:
        for _ax in (*lg.measured_axes, *lg.measured_speeds):
            out.append(slice(start, start + lg.n))
            start += lg.n
    return out


def _excitation_steps(names: Sequence[str], x: np.ndarray, base: HeliParams) -> np.ndarray:
    """:data:`EXCITATION_STEP` of each value in scaled units (of its search box where the
    value is (nearly) 0: a term the base lacks, :data:`ABSENT`)."""
    scale = _scale(names, base)
    box = np.array([max(abs(b) for b in bounds_for(n, base)) for n in names]) / scale
    return EXCITATION_STEP * np.where(np.abs(x) > ABSENT * box, np.abs(x), box)


def _collinearity(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column norms, singular values and right singular vectors of the normalised Jacobian."""
    norms = np.linalg.norm(jac, axis=0)
    s = jac / np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(s, full_matrices=False)
    return norms, sv, vt


def fit_logs(
    logs: Sequence[ExperimentLog],
    base: HeliParams,
    *,
    backlash: bool = True,
    fit: Sequence[str] | None = None,
    starts: int = 4,
    seed: int = 0,
    start_window_s: float = 10.0,
    max_nfev: int = 40,
    references: Mapping[str, float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit ``base`` to ``logs`` jointly (:class:`LogFit` does the work).

    Parameters
    ----------
    logs
        The experiments (the part to fit: a holdout tail is cut off by the caller).
    base
        Starting and reference parameter set; held parameters keep its values.
    backlash
        Simulate the gear slack.
    fit
        Parameters to fit, overriding the identifiability analysis (each is fitted and
        reported identified only if the numerical test agrees).
    starts
        Number of starting points: the base, the equation-error estimate
        (:mod:`~.initial`) and seeded draws in the box.
    seed
        Seed of the starting points.
    start_window_s
        The starts are compared on the first ``start_window_s`` of each log; the best one
        is then refined on the whole logs.
    max_nfev
        Evaluation budget of the final least-squares solve (each start gets an eighth,
        each refit after a tie a quarter).
    references
        Parameters the lab measured (``--reference``), name -> absolute uncertainty (SI);
        ``base`` holds their measured values. They are held, and in every budget they are
        moved by that uncertainty instead of :data:`~.uncertainty.HELD_UNCERTAINTY`. A
        reference inertia or mass stated here counts with its uncertainty; one left
        unstated stays the gauge (the others identified relative to it).
    progress
        Optional callback receiving one-line status messages.

    Raises
    ------
    ValueError
        If ``fit`` names a parameter that cannot be fitted, or ``seed`` is out of range.
    TypeError
        If ``seed`` is not an integer.
    """
    return LogFit(logs, base, backlash=backlash, fit=fit, starts=starts, seed=seed,
                  start_window_s=start_window_s, max_nfev=max_nfev, references=references,
                  progress=progress).run()


@dataclass
class _Selection:
    """What a fit may move, from structure and the user's ``--fit`` / ``--reference``."""

    candidates: list[str]        #: parameters the fit starts with
    listed: list[str]            #: the summary's parameters: fitted or held
    held_candidates: list[str]   #: held values whose error could bias the fit
    structural: dict[str, str]   #: parameters left out, with the reason


@dataclass
class _State:
    """Where the fit stands: the fitted names, the last solve and its parameter set."""

    names: list[str]
    sol: object                  #: scipy's OptimizeResult of the last solve
    current: HeliParams


class LogFit:
    """One joint fit of ``base`` to ``logs``: the steps of :func:`fit_logs` as methods.

    :meth:`run` chooses the parameters (:meth:`select`), picks the best start on a window
    of every log (:meth:`best_start`), runs the tie rounds on the windows and then on the
    whole logs (:meth:`tie_rounds`, each a :meth:`tie_round` and a :meth:`refit`), takes
    the mirror solution nearer the base (:meth:`mirror`) and determines the fitted values
    (:meth:`determination`). Arguments as :func:`fit_logs`."""

    def __init__(self, logs: Sequence[ExperimentLog], base: HeliParams, *,
                 backlash: bool = True, fit: Sequence[str] | None = None, starts: int = 4,
                 seed: int = 0, start_window_s: float = 10.0, max_nfev: int = 40,
                 references: Mapping[str, float] | None = None,
                 progress: Callable[[str], None] | None = None) -> None:
        self.logs = list(logs)
        self.base = base
        self.backlash = backlash
        self.starts = starts
        self.max_nfev = max_nfev
        self.references = dict(references or {})
        self.say = progress or (lambda msg: log.info("%s", msg))
        self.rng = np.random.default_rng(check_seed(seed))
        self.short = [lg.head(min(lg.n, max(3, int(round(start_window_s / lg.period)) + 1)))
                      for lg in self.logs]
        self.ties: list[Tie] = []
        #: the residual rows of the sets this fit simulated, shared by its problems
        self.residuals = _Residuals()
        self.selection = self.select(fit)
        #: physics steps per sample on the start windows: half the twin's on a physical
        #: base (its batch steps from Python, so the window phase is most of a fit's cost;
        #: the whole-log refit and the budgets run at the twin's own), else the twin's
        self.coarse = (max(1, base.physics_substeps // 2)
                       if getattr(base, "physical", False) else None)
        #: the same for the whole logs' Jacobian columns (and their base point) on a
        #: physical base: their residual stays at the twin's step (:class:`_Problem`)
        self.jac_coarse = self.coarse

    # ------------------------------------------------------------------ the parameters
    def select(self, fit: Sequence[str] | None) -> _Selection:
        """The candidates by structure, or ``fit``'s list, less the references."""
        base, references = self.base, self.references
        candidates, structural = candidate_parameters(self.logs, base, backlash=self.backlash)
        held_candidates = list(candidates)
        listed = list(candidates)
        if "kappa" in candidates:
            # eq. (1) and the thrust gains enter the plant only as the products K kappa (the
            # gear chain scales with kappa exactly), so no log can tell kappa from the
            # gains: it is held, and its error enters the gains' budgets
            candidates.remove("kappa")
            structural["kappa"] = ("gear slope: the thrust gains enter only as K kappa, so "
                                   "the logs fix those products; held, and its possible "
                                   "error enters the gains' budgets (--fit kappa fits it "
                                   "anyway)")
        ref_reasons = {name: (f"reference: measured {float(getattr(base, name)):.6g} ± "
                              f"{u:.3g} (--reference); that uncertainty enters the budgets")
                       for name, u in references.items()}
        for name in references:
            if name in candidates:
                candidates.remove(name)
            if name not in held_candidates:
                held_candidates.append(name)
        structural.update(ref_reasons)
        if fit is not None:
            clash = [n for n in fit if n in references]
            if clash:
                raise ValueError(f"--fit and --reference both name {', '.join(clash)}: a "
                                 "reference is held at its measured value")
            allowed = fittable(base)
            unknown = [n for n in fit if n not in allowed]
            if unknown:
                raise ValueError(f"--fit: cannot fit {', '.join(unknown)} (fittable: "
                                 f"{', '.join(allowed)})")
            structural = {n: "not in --fit" for n in allowed if n not in fit}
            structural.update(ref_reasons)
            candidates = [n for n in allowed if n in fit]
            held_candidates = list(candidates) + [n for n in references
                                                  if n not in candidates]
            listed = list(candidates)
        if not candidates:
            raise ValueError("nothing to fit: " + "; ".join(f"{k}: {v}"
                                                          for k, v in structural.items()))
        return _Selection(candidates, listed, held_candidates, structural)

    # ------------------------------------------------------------------ the steps
    def best_start(self) -> _State:
        """Several starts on a window of every log; the one of least cost."""
        base, names = self.base, list(self.selection.candidates)
        coarse = _Problem(self.short, base, self.backlash, names, base, self.coarse,
                          residuals=self.residuals)
        x_base = np.array([float(getattr(base, n)) for n in names]) / coarse.scale
        # (the equation-error start writes eqs. (4)-(5): not the physical structure's rotors)
        guess = {} if getattr(base, "physical", False) else equation_error_start(
            self.logs, base, names, {n: bounds_for(n, base) for n in names})
        x_guess = coarse.x_of(base.replace(**guess)) if guess else None
        points = _starts(coarse, x_base, max(1, self.starts), self.rng)
        if x_guess is not None:   # the equation-error start replaces the last random draw
            points = [points[0], x_guess, *points[1:]][:max(2, self.starts)]
        best = None
        for k, x0 in enumerate(points):
            try:
                sol = coarse.solve(x0, max_nfev=max(3, self.max_nfev // 8))
            except ValueError as exc:          # a start where the twin cannot run
                self.say(f"start {k + 1}: skipped ({exc})")
                continue
            self.say(f"start {k + 1}/{len(points)}: cost {sol.cost:.4g}")
            if best is None or sol.cost < best.cost:
                best = sol
        if best is None:
            raise ValueError("no starting point could be simulated")
        return _State(names, best, coarse.params_at(best.x))

    def refit(self, data: Sequence[ExperimentLog], names: list[str], start: HeliParams,
              budget: int, problem: _Problem | None = None) -> tuple[object, HeliParams]:
        """Solve for ``names`` on ``data`` from ``start`` within ``budget`` evaluations
        (on ``problem``, whose cached residual and Jacobian at ``start`` are reused, if
        given)."""
        problem = problem or _Problem(data, self.base, self.backlash, names, start,
                                      self.coarse if data is self.short else None,
                                      None if data is self.short else self.jac_coarse,
                                      residuals=self.residuals)
        sol = problem.solve(problem.x_of(start), max_nfev=budget)
        return sol, problem.params_at(sol.x)

    def _span_ties(self, jac: np.ndarray, all_names: list[str]) -> tuple[list[str],
                                                                         np.ndarray]:
        """The names outside the correlated (kept) groups and their Jacobian columns, the
        groups' span projected out. A column that lies (nearly) in that span carries no
        information of its own: it joins the last kept group (as a new kept tie), and the
        others are tested against the widened span in turn."""
        while True:
            frozen = {m for t in self.ties if t.kept for m in (t.held, *t.with_)}
            cols = [i for i, n in enumerate(all_names) if n not in frozen]
            names = [all_names[i] for i in cols]
            sub = jac[:, cols]
            if not frozen or not names:
                return names, sub
            group = jac[:, [i for i, n in enumerate(all_names) if n in frozen]]
            group = group / np.maximum(np.linalg.norm(group, axis=0), 1e-300)
            u, gs, _ = np.linalg.svd(group, full_matrices=False)
            basis = u[:, gs > 1e-8 * gs.max()]
            unit = sub / np.maximum(np.linalg.norm(sub, axis=0), 1e-300)
            sub = unit - basis @ (basis.T @ unit)
            inside = [n for n, c in zip(names, np.linalg.norm(sub, axis=0), strict=True)
                      if c * COLLINEARITY_MAX < 1.0]
            if not inside:
                return names, sub
            kept = next(t for t in reversed(self.ties) if t.kept)
            self.ties.append(Tie(inside[0], tuple(inside[1:]) + (kept.held, *kept.with_),
                                 f"in the span of the correlated {', '.join(sorted(frozen))}",
                                 kept=True))

    def tie_round(self, sol: object, all_names: list[str],
                  data: Sequence[ExperimentLog], *, window: bool = False) -> set[str]:
        """Test the fitted set at ``sol``; record and return what to hold (empty: done).

        The members of a correlated group whose hold was undone stay out of the test, so
        that it looks for the next combination among the others. On the start ``window``
        a parameter the window does not excite (a tail rotor that starts later in the log)
        is left out of the test but not held: the whole logs judge it."""
        effect = _excitation(sol.jac, _segments(data),
                             _excitation_steps(all_names, sol.x, self.base))
        # on a start window, a rotor at 0 V throughout (switched on later in the log) is no
        # member of a collinear group there either: its few columns (the resting rotor's
        # drag on a moving beam) would tie it at the base's values
        still = _still_rotors(data) if window else frozenset()
        dead = [n for i, n in enumerate(all_names)
                if effect[i] < EXCITATION_MIN_FIT or n in still]
        # a column the logs do not excite is no member of a correlated group (its zero
        # column would lie "in the span" of any): it is tested apart, first
        live = [i for i, n in enumerate(all_names) if n not in dead]
        names, jac = self._span_ties(sol.jac[:, live], [all_names[i] for i in live])
        if window:
            dead = []
        if not names and not dead:
            return set()
        if names:
            _, sv, vt = _collinearity(jac)
            self.say(f"{len(names)} parameters: cost {sol.cost:.4g}, collinearity index "
                     f"{1 / max(sv[-1], 1e-300):.3g}")
        if dead:
            self.ties.extend(Tie(n, (), "the logs do not excite it: moving it by "
                                    f"{100 * EXCITATION_STEP:.0f} % changes no log's fit by "
                                    f"{EXCITATION_MIN_FIT:g} %") for n in dead)
            return set(dead)
        if len(names) > 1 and sv[-1] * COLLINEARITY_MAX < 1.0:
            v = np.abs(vt[-1])
            members = [n for n, c in zip(names, v, strict=True) if c >= TIE_SHARE * v.max()]
            # hold one the others can best stand in for (a large share of the null
            # direction), and among those the one a lab measures most easily
            top = [n for n, c in zip(names, v, strict=True) if c >= HOLD_SHARE * v.max()]
            # a reference among the members is the gauge: holding it cannot spoil the fit
            refs = [n for n in members if n in _references(self.base)]
            # the cost's gradient (the Jacobian's own columns): which way the residual asks
            cols = [all_names.index(n) for n in names]
            grad = dict(zip(names, sol.jac[:, cols].T @ sol.fun, strict=True))
            held = _held_of(members, top, refs, grad, self.base)
            self.say("collinear: " + ", ".join(f"{n} {c / v.max():.2f} (gradient {grad[n]:+.3g})"
                                               for n, c in zip(names, v, strict=True)
                                               if n in members) + f"; holds {held}")
            self.ties.append(Tie(held, tuple(m for m in members if m != held),
                                 f"collinear in the logs, index {1 / sv[-1]:.3g}"))
            return {held}
        return set()

    def hold_unexcited(self, state: _State) -> tuple[_State, _Problem | None]:
        """Before the whole logs' refit: hold what the whole logs do not excite (the test of
        :meth:`tie_round`, on the Jacobian at the windows' result), so that no column of it
        is computed in every iteration of that refit, nor a refit repeated after it is held
        there. Returns the state (those held at base) and, if none is held, the problem
        whose residual and Jacobian at that state the refit reuses."""
        names = state.names
        problem = _Problem(self.logs, self.base, self.backlash, names, state.current,
                           jac_substeps=self.jac_coarse, residuals=self.residuals)
        x = problem.x_of(state.current)
        jac = problem.jac(x)
        effect = _excitation(jac, _segments(self.logs),
                             _excitation_steps(names, x, self.base))
        dead = [n for n, e in zip(names, effect, strict=True) if e < EXCITATION_MIN_FIT]
        if not dead or len(dead) == len(names):
            return state, problem
        self.ties.extend(Tie(n, (), "the logs do not excite it: moving it by "
                                f"{100 * EXCITATION_STEP:.0f} % changes no log's fit by "
                                f"{EXCITATION_MIN_FIT:g} %") for n in dead)
        start = state.current.replace(**{n: float(getattr(self.base, n)) for n in dead})
        return _State([n for n in names if n not in dead], state.sol, start), None

    def tie_rounds(self, state: _State, data: Sequence[ExperimentLog], budget: int) -> _State:
        """Test collinearity, tie, refit, until the fitted set is identifiable. A hold that
        spoils the fit (the base value of the held parameter is too far off for the others
        to make up) is undone: the combination is then reported as correlated, its members
        fitted and none of them identified."""
        names, sol, current = state.names, state.sol, state.current
        while names:
            hold = self.tie_round(sol, names, data, window=data is self.short)
            if not hold:
                break
            kept = [n for n in names if n not in hold]
            start = current.replace(**{n: float(getattr(self.base, n)) for n in hold},
                                    **_rescaled(current, self.base, hold, kept))
            if not kept:
                names, current = kept, start
                break
            new_sol, new_current = self.refit(data, kept, start, budget)
            last = self.ties[-1]
            if (new_sol.cost > SPOIL_FACTOR * sol.cost + 1e-12 and last.with_
                    and not _gauge(last.held, self.base)):
                self.ties[-1] = Tie(last.held, last.with_, last.reason, kept=True)
                continue
            names, sol, current = kept, new_sol, new_current
        return _State(names, sol, current)

    def mirror(self, state: _State) -> HeliParams:
        """Of two equivalent solutions (the pitch torque scale's mirror), the one nearer
        the base: the lab's prior, not whichever the starts happened to reach."""
        base, current, names = self.base, state.current, state.names
        m = _mirror(self.logs, base, current, names) if names else None
        if (m is not None and abs(math.log(m.L / base.L)) < abs(math.log(current.L / base.L))
                and _equivalent(self.logs, base, self.backlash, names, current, m)):
            self.say(f"the pitch torque scale has a mirror solution (L {current.L:.4g} -> "
                     f"{m.L:.4g} m, every pitch torque and Jp + m (L^2 + h^2) scaled "
                     "alike); taking the one nearer the base")
            return m
        return current

    def determination(self, state: _State) -> Determination | None:
        """The budgets of the fitted parameters (None when nothing is fitted)."""
        if not state.names:
            return None
        det = _determination(self.logs, self.base, self.backlash, state.names,
                             state.current, self.selection.held_candidates, self.references,
                             self.residuals)
        for n, b in zip(det.names, det.budget, strict=True):
            self.say(f"{n}: {det.describe(n)} -> budget {100 * b:.3g} %")
        return det

    def run(self) -> FitResult:
        """The whole fit: start, tie rounds on the windows and on the whole logs, mirror,
        determination."""
        wall0 = time.perf_counter()
        quarter = max(3, self.max_nfev // 4)
        # the physical twin's whole logs cost a Python-stepped batch per evaluation: there
        # the windows do the searching; on the whole logs, what they do not excite is held
        # first, a refit of half the budget takes Jacobian columns at the coarse step, a
        # second of a quarter (a fresh trust region) the twin's step, and each refit after
        # a tie gets a quarter (docs/calibration.md section 10)
        physical = getattr(self.base, "physical", False)
        state = self.best_start()
        state = self.tie_rounds(state, self.short, quarter)
        if state.names:
            budget = max(3, self.max_nfev // 2) if physical else self.max_nfev
            problem = None
            if physical:
                state, problem = self.hold_unexcited(state)
            sol, current = self.refit(self.logs, state.names, state.current, budget, problem)
            if physical:
                # a second refit from there, in a fresh trust region and with the columns at
                # the twin's step: the refit a tie round made after the first when it held
                # what the whole logs do not excite (now held before it), whose restart the
                # fit needs
                sol, current = self.refit(self.logs, state.names, current, quarter,
                                          _Problem(self.logs, self.base, self.backlash,
                                                   state.names, current,
                                                   residuals=self.residuals))
            state = _State(state.names, sol, current)
        state = self.tie_rounds(state, self.logs, quarter if physical else self.max_nfev)
        state = _State(state.names, state.sol, self.mirror(state))
        det = self.determination(state)
        if det is not None:
            ci, corr = det.ci95(), det.correlation
            _, sv, _ = _collinearity(state.sol.jac)
            gamma = float(1.0 / max(sv[-1], 1e-300))
        else:
            ci, corr, gamma = {}, np.zeros((0, 0)), 1.0
        # identified: its budget (95 % half-width at the effective sample size, which a
        # collinear group's members share through the covariance; the shift a wrong held
        # value causes; the mirror solution; the remaining step) is under BUDGET_MAX
        return FitResult(params=state.current, base=self.base,
                         names=tuple(self.selection.listed), fitted=tuple(state.names),
                         identified=det.identified() if det is not None else (),
                         ties=self.ties, structural=self.selection.structural, ci95=ci,
                         correlation=corr, collinearity_index=gamma,
                         cost=float(state.sol.cost), starts=self.starts,
                         nfev=self.residuals.simulated,
                         wall_s=time.perf_counter() - wall0, determination=det)


def _determination(logs: Sequence[ExperimentLog], base: HeliParams, backlash: bool,
                   names: Sequence[str], current: HeliParams,
                   held_candidates: Sequence[str],
                   references: Mapping[str, float] | None = None,
                   residuals: _Residuals | None = None) -> Determination:
    """The :class:`~.uncertainty.Determination` of the fitted ``names`` at ``current``.

    The held parameters that could bias the fit are those the logs excite by structure
    (``held_candidates``), are not fitted and are no reference, and to which the logs are
    sensitive. For each, the fit is repeated from ``current`` with that value moved by its
    stated uncertainty (``references``, from ``--reference``), else by
    :data:`~.uncertainty.HELD_UNCERTAINTY` (a value of 0, a term the base lacks, by that
    share of its search box). A reference mass or inertia counts only where stated.
    ``residuals``: the fit's kept rows (the last refit's columns are not simulated again)."""
    references = dict(references or {})
    held = [n for n in held_candidates
            if n not in names and (n not in _references(base) or n in references)]
    full = _Problem(logs, base, backlash, [*names, *held], current, residuals=residuals)
    x = full.x_of(current)
    jac = full.jac(x)
    r = full.fun(x)
    nf = len(names)

    def uncertainty(h: str) -> float:
        if h in references:
            return float(references[h])
        v = abs(float(getattr(current, h)))
        box = max(abs(b) for b in bounds_for(h, base))
        return HELD_UNCERTAINTY * (v if v > ABSENT * box else box)

    # a held value counts where moving it by its uncertainty changes the fit
    moves = np.array([uncertainty(h) for h in full.names[nf:]]) / full.scale[nf:]
    effect = _excitation(jac[:, nf:], _segments(logs), moves)
    live = [h for h, e in zip(full.names[nf:], effect, strict=True) if e >= HELD_MIN_FIT]
    values = x[:nf] * full.scale[:nf]
    moved = {h: uncertainty(h) for h in live}
    if getattr(base, "physical", False):
        # the physical twin steps in Python (its thrust follows the spin speed), so a refit
        # per held value would dominate the run: its shift is the Gauss-Newton
        # compensation of the fitted parameters instead, from the Jacobian already at hand
        shifts = _compensation_shifts(full, jac, nf, moved)
    else:
        shifts = _refit_shifts(logs, base, backlash, names, current, values, moved)
    mirror = _mirror(logs, base, current, names)
    if mirror is not None and _equivalent(logs, base, backlash, names, current, mirror):
        problem = _Problem(logs, base, backlash, names, current)
        shifts = np.column_stack([shifts, np.abs(problem.x_of(mirror) * problem.scale
                                                 - values)])
        live = [*live, "pitch torque scale (mirror solution)"]
    segments, floor = _noise_floor(full)
    return determine(jac[:, :nf], r, segments, floor, names, values,
                     full.scale[:nf], shifts, live)


def _compensation_shifts(full: _Problem, jac: np.ndarray, nf: int,
                         moved: Mapping[str, float]) -> np.ndarray:
    """(nf, H) Gauss-Newton compensation of the ``nf`` fitted parameters (physical units)
    when each held value moves by ``moved[h]``."""
    shifts = np.zeros((nf, len(moved)))
    jf = jac[:, :nf]
    for k, (h, dv) in enumerate(moved.items()):
        j = full.names.index(h)
        comp = np.linalg.lstsq(jf, -jac[:, j] * (dv / full.scale[j]), rcond=None)[0]
        shifts[:, k] = np.abs(comp) * full.scale[:nf]
    return shifts


def _refit_shifts(logs: Sequence[ExperimentLog], base: HeliParams, backlash: bool,
                  names: Sequence[str], current: HeliParams, values: np.ndarray,
                  moved: Mapping[str, float]) -> np.ndarray:
    """(nf, H) shifts of the fitted parameters when each held value moves by
    ``moved[h]`` and the fit is repeated (:data:`HELD_REFIT_NFEV` evaluations)."""
    shifts = np.zeros((len(names), len(moved)))
    for k, (h, dv) in enumerate(moved.items()):
        v = float(getattr(current, h))
        lo, hi = bounds_for(h, base)
        to = float(np.clip(v + dv, lo, hi)) if v + dv <= hi else float(v - dv)
        try:
            problem = _Problem(logs, base, backlash, names, current.replace(**{h: to}))
            sol = problem.solve(problem.x_of(current), max_nfev=HELD_REFIT_NFEV)
            # a refit that stopped short would understate the shift: add what is left of
            # its Gauss-Newton step
            left = np.linalg.lstsq(sol.jac, -sol.fun, rcond=None)[0]
            shifts[:, k] = (np.abs(sol.x * problem.scale - values)
                            + np.abs(left) * problem.scale)
        except ValueError:      # the moved value breaks a rule: count it as unknown
            shifts[:, k] = np.inf
    return shifts


def _noise_floor(full: _Problem) -> tuple[list[slice], np.ndarray]:
    """The residual's segments (one per log axis) and the quantisation noise floor
    (w q)^2 / 12 of each sample."""
    segments, floor, start = [], [], 0
    for lg, ws in zip(full.logs, full.weights, strict=True):
        for ax, w in ws.items():
            segments.append(slice(start, start + lg.n))
            q = 0.0 if isinstance(ax, tuple) else lg.quantum[ax]
            floor.append(np.full(lg.n, (w * q) ** 2 / 12.0))
            start += lg.n
    return segments, np.concatenate(floor)


def _mirror(logs: Sequence[ExperimentLog], base: HeliParams, current: HeliParams,
            names: Sequence[str]) -> HeliParams | None:
    """The other exact solution of the pitch torque scale, if the fitted set can reach it.

    Scaling every pitch torque (thrust, damping, friction, gravity through L and h) by
    s leaves the pitch motion unchanged if the pitch inertia ``Jp + m (L^2 + h^2)`` scales
    by s too; with ``L, h -> s L, s h`` that holds for s = 1 and for
    ``s* = Jp / (m (L^2 + h^2))``. A log therefore cannot tell the two apart, although Jp
    is held as the reference. The yaw constants follow the yaw inertia ``Jy + m r^2``
    (r the arm's horizontal radius at the locked pitch). None where the fitted set does
    not hold L, or the mirror leaves the search box.
    """
    if "L" not in names or "Jp" in names or getattr(base, "physical", False):
        return None
    lever = current.L**2 + current.h**2
    if lever <= 0:
        return None
    s = current.Jp / (current.m * lever)
    if abs(s - 1.0) < 1e-9:
        return None
    theta0 = next((lg.initial_state[0] for lg in logs if lg.lock == "pitch"), 0.0)
    r = current.L * math.cos(theta0) + current.h * math.sin(theta0)
    f_yaw = (current.Jy + current.m * (s * r) ** 2) / (current.Jy + current.m * r**2)
    changes = {}
    for n in names:
        v = float(getattr(current, n))
        if n in _TORQUE_SCALED["Jp"]:
            changes[n] = v * s
        elif n in _TORQUE_SCALED["Jy"]:
            changes[n] = v * f_yaw
    for n, v in changes.items():
        lo, hi = bounds_for(n, base)
        if not lo <= v <= hi:
            return None
    try:
        return current.replace(**changes)
    except ValueError:
        return None


def _equivalent(logs: Sequence[ExperimentLog], base: HeliParams, backlash: bool,
                names: Sequence[str], a: HeliParams, b: HeliParams) -> bool:
    """``b`` fits the logs about as well as ``a`` (cost within :data:`SPOIL_FACTOR`)."""
    problem = _Problem(logs, base, backlash, names, a)
    r = problem.residual_batch([problem.x_of(a), problem.x_of(b)])
    if not np.isfinite(r).all():
        return False
    return 0.5 * float(r[1] @ r[1]) <= SPOIL_FACTOR * 0.5 * float(r[0] @ r[0]) + 1e-12


#: What scales with an axis' inertia when its torque scale is moved (the gravity torques
#: through L and h; exact for L, h small against the radius of gyration).
_TORQUE_SCALED = {"Jp": ("Kpp", "Kpy", "Dp", "coulomb_pitch", "L", "h"),
                  "Jy": ("Kyp", "Kyy", "Dy", "coulomb_yaw")}


def _rescaled(current: HeliParams, base: HeliParams, hold: set[str],
              free: Sequence[str]) -> dict[str, float]:
    """When an inertia goes back to its base value, move the fitted constants of its axis
    by the same factor, so that the refit starts where the torque/inertia ratios (what the
    log determined) are unchanged. Not on a physical base: there ``Jp``, ``Jy`` are the
    hinges' small remainders beside the beam's inertia (the gauges ``beam_iyy``,
    ``beam_izz``), so their ratio to the base is no torque scale (a preset's Jy, 36x below
    unit F's, cut Dy and coulomb_yaw by that)."""
    out: dict[str, float] = {}
    if getattr(base, "physical", False):
        return out
    for ref, scaled in _TORQUE_SCALED.items():
        if ref not in hold:
            continue
        factor = float(getattr(base, ref)) / float(getattr(current, ref))
        for n in scaled:
            if n in free:
                lo, hi = bounds_for(n, base)
                out[n] = float(np.clip(getattr(current, n) * factor, lo, hi))
    return out
