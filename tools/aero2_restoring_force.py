"""Unit D's restoring-force surface: the beam's real gravity curve and damping law, from its logs.

The restoring-force-surface method (Masri and Caughey, J. Appl. Mech. 46, 1979) on the two
public pitch steps of unit D, a Quanser AERO 2 with yaw locked (``../shared/data/aero``,
PROVENANCE.md). For a one-DOF hinge, J theta'' = T(t) - R(theta, theta'), so with the thrust
torque T taken from the *measured* rotor speed (T = kT w|w| arm) and theta'' from the encoder,
each sample gives one point of the restoring torque

    R = T - J theta''    (N m; tau_r = J theta'' - T is -R)

over the (theta, theta') plane, with no model of the hinge. Whatever the beam's gravity,
springs and friction are, they are that surface: its theta dependence at theta' ~ 0 is the
static curve, its theta' dependence at fixed theta the damping law. theta, theta', theta'' are
one cubic Savitzky-Golay fit (``--window``, s) to the encoder angle (quantum 2 pi/2880); the
speed is smoothed by the same filter, so T and theta'' share its (zero) delay. The angle is
given from level: the log's own angle plus its rest from the body accelerometer
(``atan2(x_acc, z_acc)`` over the first 0.4 s).

kT and J come from ``--params`` (default the unit D file: kT 1.157e-5, arm 0.167 m, J 0.0232
kg m^2). At constant rotor speed a wrong kT only shifts R by a constant, so every slope and
damping figure below is independent of it; J scales all of R's dynamic part.

Printed, per log: the quantisation floor of R (the filter run on the log's smoothed angle
re-quantised); the surface binned over (theta, theta'); the static curve; the additive fit
R = G(theta) + F(theta') on the swing after the rise (G piecewise linear, F viscous, Coulomb
and quadratic variants, with standard errors); the equivalent-linear law per 6 s window with
the Coulomb and quadratic-drag constants each window's damping implies (the one that stays
constant is the law); the memory test (R's slope in one angle band when the beam passes it
in large swings and in small ones; tests/test_aero2_restoring_force.py measures how far a
memoryless beam under the logs' random forcing spreads it); the start (the encoder's first
count, the release taken back from the rates, the torque let go); the torque along the rise
beyond the swing's law, and on the first passage of the 8 V peak against the later ones; a
replay with the surface's laws and no fit from the log's state at several times; and the
weighted rise against the unweighted surface plus a rigid point weight. ``--figure PATH``
(the ``figures`` extra) plots R over theta, coloured by theta'. docs/calibration.md (unit D,
"The restoring-force surface") has the output and what it settles.

Usage::

    python tools/aero2_restoring_force.py [--data ../shared/data/aero] [--window 0.35] \\
        [--params docs/calibration/quanser-aero2-unitD.toml] [--figure rfs.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from twin.plant.equations import pitch_inertia
from twin.plant.params import load_params

ROOT = Path(__file__).resolve().parent.parent
#: ../shared/data/aero beside the project (or beside the worktrees' folder)
DATA = next((d for d in (ROOT.parent / "shared", ROOT.parent.parent / "shared")
             if d.is_dir()), ROOT.parent / "shared") / "data" / "aero"
UNIT_D = ROOT / "docs" / "calibration" / "quanser-aero2-unitD.toml"
QUANTUM = 2.0 * np.pi / 2880.0


@dataclasses.dataclass(frozen=True)
class Log:
    """One unit D log and the spans the analysis reads (s)."""

    tag: str
    file: str
    swing: tuple[float, float]   # after the rise, before the random forcing takes over
    late: tuple[float, float]    # the small late swing
    band: float                  # half width of the memory test's angle band, rad


LOGS = (Log("8V", "dondi_aero2_1dof_step8V_noweight.csv.gz", (4.0, 27.0), (27.0, 88.0), 0.03),
        Log("4V", "dondi_aero2_1dof_step4V_weight11g74.csv.gz", (8.0, 20.0), (20.0, 55.0), 0.012))


@dataclasses.dataclass(frozen=True)
class Surface:
    """A log reduced to samples of the restoring torque R = T - J theta'' (SI units)."""

    t: np.ndarray        # s
    theta: np.ndarray    # rad from level, smoothed
    rate: np.ndarray     # rad/s
    accel: np.ndarray    # rad/s^2
    thrust: np.ndarray   # N m, kT w|w| arm from the measured speed
    r: np.ndarray        # N m
    free: np.ndarray     # bool: off the start pose, away from the filter's edges
    rest: float          # rad from level, the accelerometer's angle at the start
    inertia: float       # kg m^2
    floor: float         # N m, R's standard deviation from the encoder's quantisation


def read_log(path: Path) -> dict[str, np.ndarray]:
    """The log's columns by name (gzip CSV with a header row)."""
    with gzip.open(path, "rt") as fh:
        d = np.genfromtxt(fh, delimiter=",", names=True)
    return {n: np.asarray(d[n], dtype=float) for n in d.dtype.names}


def reduce_log(cols: dict[str, np.ndarray], window: float, kt_arm: float,
               inertia: float) -> Surface:
    """Smooth and differentiate one log into restoring-torque samples.

    Parameters
    ----------
    cols : the log's columns (``time``, ``pitch_angle``, ``m0_speed_rad_s``, ``x_acc``,
        ``z_acc``).
    window : Savitzky-Golay window, s (cubic).
    kt_arm : thrust torque per w|w|, N m s^2/rad^2 (kT times the arm).
    inertia : pitch inertia about the hinge, kg m^2.
    """
    t, th, w = cols["time"], cols["pitch_angle"], cols["m0_speed_rad_s"]
    h = float(np.median(np.diff(t)))
    n = int(round(window / h)) | 1
    start = t < t[0] + 0.4
    rest = float(np.arctan2(cols["x_acc"][start], cols["z_acc"][start]).mean())
    smooth = savgol_filter(th, n, 3)
    acc = savgol_filter(th, n, 3, deriv=2, delta=h)
    ws = savgol_filter(w, n, 3)
    thrust = kt_arm * ws * np.abs(ws)
    free = th > th[0] + 4 * QUANTUM
    free[:n] = free[-n:] = False
    requant = np.round(smooth / QUANTUM) * QUANTUM
    floor = inertia * float(np.std(savgol_filter(requant, n, 3, deriv=2, delta=h)
                                   - savgol_filter(smooth, n, 3, deriv=2, delta=h)))
    return Surface(t, smooth + rest, savgol_filter(th, n, 3, deriv=1, delta=h), acc, thrust,
                   thrust - inertia * acc, free, rest, inertia, floor)


def hat_basis(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Piecewise-linear (hat) basis on ``knots``: a curve G is ``basis @ values``."""
    b = np.zeros((len(x), len(knots)))
    i = np.clip(np.searchsorted(knots, x) - 1, 0, len(knots) - 2)
    f = np.clip((x - knots[i]) / (knots[i + 1] - knots[i]), 0.0, 1.0)
    rows = np.arange(len(x))
    b[rows, i], b[rows, i + 1] = 1.0 - f, f
    return b


def lstsq_se(a: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares with the coefficients' standard errors (white residual assumed, so
    they are lower bounds) and the residual's RMS."""
    c, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ c
    cov = np.linalg.pinv(a.T @ a) * res.var()
    return c, np.sqrt(np.diag(cov)), float(res.std())


def span(s: Surface, t0: float, t1: float) -> np.ndarray:
    return s.free & (s.t >= t0) & (s.t < t1)


def binned_surface(s: Surface, th_step: float = 0.1, rate_step: float = 0.1,
                   min_count: int = 25) -> list[tuple[float, float, float, int]]:
    """Mean R (N m) per (theta, theta') cell with ``min_count`` samples or more:
    rows of (theta centre, rate centre, R, count)."""
    th, v, r = s.theta[s.free], s.rate[s.free], s.r[s.free]
    ti = np.floor(th / th_step).astype(int)
    vi = np.floor(v / rate_step + 0.5).astype(int)
    rows = []
    for a in np.unique(ti):
        for b in np.unique(vi[ti == a]):
            m = (ti == a) & (vi == b)
            if m.sum() >= min_count:
                rows.append(((a + 0.5) * th_step, b * rate_step, float(r[m].mean()), int(m.sum())))
    return rows


def swing_fit(s: Surface, t0: float, t1: float, n_knots: int = 9) -> dict[str, dict]:
    """R = G(theta) + F(theta') on the swing: G piecewise linear on ``n_knots`` over the
    angles the swing visits, F one of viscous, viscous + Coulomb, viscous + quadratic.
    Each entry: the damping coefficients (N m s/rad, N m, N m s^2/rad^2) with their
    standard errors, the residual RMS (N m), and G's knots and values."""
    m = span(s, t0, t1)
    th, v, y = s.theta[m], s.rate[m], s.r[m]
    knots = np.linspace(*np.quantile(th, [0.005, 0.995]), n_knots)
    g = hat_basis(th, knots)
    out = {}
    for name, cols in (("viscous", [v]), ("viscous+coulomb", [v, np.sign(v)]),
                       ("viscous+quadratic", [v, v * np.abs(v)])):
        c, se, rms = lstsq_se(np.column_stack([g, *cols]), y)
        out[name] = {"coef": c[n_knots:], "se": se[n_knots:], "rms": rms,
                     "knots": knots, "G": c[:n_knots]}
    return out


def window_laws(s: Surface, t0: float, t1: float, width: float = 6.0) -> list[dict]:
    """The equivalent-linear law R = R0 + k (theta - centre) + c theta' per ``width`` s
    window, with the swing's amplitude A (rad) and the Coulomb constant Fc = pi w A c / 4
    (N m) and quadratic drag cd = 3 pi c / (8 w A) (N m s^2/rad^2) that would give that c
    at w = sqrt(k / J): the law whose constant stays constant as A falls is the beam's."""
    rows = []
    for a in np.arange(t0, t1 - width + 1e-9, width):
        m = span(s, a, a + width)
        if m.sum() < 100:
            continue
        centre = float(s.theta[m].mean())
        (k, c, r0), _, rms = lstsq_se(np.column_stack(
            [s.theta[m] - centre, s.rate[m], np.ones(m.sum())]), s.r[m])
        amp = float(np.ptp(s.theta[m]) / 2.0)
        w = np.sqrt(max(k, 1e-12) / s.inertia)
        rows.append({"t": a, "centre": centre, "A": amp, "k": k, "c": c, "R0": r0,
                     "rms": rms, "Fc": np.pi * w * amp * c / 4.0,
                     "cd": 3.0 * np.pi * c / (8.0 * w * amp)})
    return rows


def memory_split(s: Surface, log: Log) -> dict[str, tuple[float, float, float]]:
    """R's slope dR/dtheta (N m/rad, its standard error) and the rate's RMS in one band of
    angle about the late rest, once from the large early swings and once from the small
    late ones. A restoring torque that is a function of (theta, theta') has one slope
    there; a different one means the torque remembers the motion (pre-sliding)."""
    late = span(s, *log.late)
    centre = float(np.median(s.theta[late]))
    out = {}
    for name, (t0, t1) in (("early", log.swing), ("late", log.late)):
        m = span(s, t0, t1) & (np.abs(s.theta - centre) < log.band)
        c, se, _ = lstsq_se(np.column_stack(
            [s.theta[m] - centre, s.rate[m], np.ones(m.sum())]), s.r[m])
        out[name] = (float(c[0]), float(se[0]), float(s.rate[m].std()))
    out["centre"] = (centre, 0.0, 0.0)
    return out


def swing_law(law: dict, x: float) -> float:
    """The swing fit's G at ``x`` (N m), extended linearly beyond its knots by at most
    their span; NaN farther out (a local law is not extrapolated across the rise)."""
    knots, g = law["knots"], law["G"]
    reach = knots[-1] - knots[0]
    if x < knots[0]:
        return (g[0] + (g[1] - g[0]) / (knots[1] - knots[0]) * (x - knots[0])
                if knots[0] - x <= reach else float("nan"))
    if x > knots[-1]:
        return (g[-1] + (g[-1] - g[-2]) / (knots[-1] - knots[-2]) * (x - knots[-1])
                if x - knots[-1] <= reach else float("nan"))
    return float(np.interp(x, knots, g))


def rise_excess(s: Surface, law: dict, t_end: float, step: float = 0.2) -> list[tuple]:
    """Along the rise: (t, theta, theta', T, R, R - swing law) every ``step`` s, the swing
    law being the viscous fit's G (:func:`swing_law`) and c theta'."""
    rows = []
    for tt in np.arange(0.0, t_end + 1e-9, step):
        i = int(np.argmin(np.abs(s.t - tt)))
        ex = s.r[i] - swing_law(law, s.theta[i]) - law["coef"][0] * s.rate[i]
        rows.append((tt, s.theta[i], s.rate[i], s.thrust[i], s.r[i], ex))
    return rows


def first_passage(s: Surface, law: dict, band: tuple[float, float] = (-0.13, -0.06),
                  t_split: float = 3.05, min_rate: float = 0.1) -> dict[str, tuple]:
    """R beyond the swing law in one band of angle (rad from level) while the beam rises
    through it faster than ``min_rate`` (rad/s), on the first passage (before ``t_split``
    s) and on the later ones: (mean excess N m, mean rate rad/s, samples, and what a
    damping law c theta'^n taking the first passage's excess would give the later samples,
    for n = 1, 2, 4). A torque that is a function of (theta, theta') must give the later
    passages that."""
    out, coef = {}, {}
    for name, when in (("first", s.t < t_split), ("later", s.t >= t_split)):
        m = s.free & when & (s.theta >= band[0]) & (s.theta < band[1]) & (s.rate > min_rate)
        idx = np.flatnonzero(m)
        ex = np.array([s.r[i] - swing_law(law, s.theta[i]) - law["coef"][0] * s.rate[i]
                       for i in idx])
        v = s.rate[idx]
        if name == "first":
            coef = {n: ex.mean() / np.mean(v**n) for n in (1, 2, 4)}
        pred = tuple(float(coef[n] * np.mean(v**n)) for n in (1, 2, 4)) if len(idx) else ()
        out[name] = ((float(ex.mean()), float(v.mean()), len(idx), pred)
                     if len(idx) else (float("nan"), float("nan"), 0, ()))
    return out


def replay(s: Surface, angle: np.ndarray, law: dict, t_from: float, coulomb: float = 0.0,
           viscous: float | None = None, substeps: int = 2) -> np.ndarray:
    """Re-simulate the beam from the log's state at ``t_from`` s with the surface's own laws
    and no fit: J theta'' = T(t) - G(theta) - c theta' - Fc sign(theta'), T from the
    measured speed, G the swing law (:func:`swing_law`, extended linearly without limit),
    c the swing fit's viscous constant unless ``viscous`` is given, semi-implicit Euler at
    the log's period / ``substeps``, the start pose a stop. Before ``t_from`` it returns the
    log's ``angle`` (rad from level)."""
    knots, g = law["knots"], law["G"]
    c = law["coef"][0] if viscous is None else viscous
    lo = (g[1] - g[0]) / (knots[1] - knots[0])
    hi = (g[-1] - g[-2]) / (knots[-1] - knots[-2])
    i0 = int(np.argmin(np.abs(s.t - t_from)))
    out = angle.copy()
    x, v = float(angle[i0]), float(s.rate[i0])
    h = float(s.t[1] - s.t[0]) / substeps
    for k in range(i0, len(s.t)):
        out[k] = x
        for _ in range(substeps):
            gx = (g[0] + lo * (x - knots[0]) if x < knots[0] else
                  g[-1] + hi * (x - knots[-1]) if x > knots[-1] else np.interp(x, knots, g))
            v += h * (s.thrust[k] - gx - c * v - coulomb * np.sign(v)) / s.inertia
            x += h * v
            if x < s.rest:
                x, v = s.rest, max(v, 0.0)
    return out


def fit_percent(y: np.ndarray, yh: np.ndarray) -> float:
    """calibrate's measure: 100 (1 - |y - yh| / |y - mean y|)."""
    return float(100.0 * (1.0 - np.linalg.norm(y - yh) / np.linalg.norm(y - y.mean())))


#: (label, t_from s, Coulomb N m or None for the swing fit's viscous law alone)
REPLAYS = (("from t = 0 (the lift-off and the first peak included)", 0.0, None),
           ("from the log's state at 2.5 s (before the first-peak braking)", 2.5, None),
           ("from 3.0 s (after it)", 3.0, None),
           ("from 3.0 s, Coulomb 0.3 mN m instead of the viscous law", 3.0, 3e-4),
           ("from 10 s", 10.0, None),
           ("from 27 s (the log exact before: the late forcing's cost)", 27.0, None))


def print_replays(s: Surface, angle: np.ndarray, law: dict) -> None:
    print("\nreplay with the surface's laws, no fit (fit %: whole log, first 27 s, from the"
          " replay's start on: what calibrate --start scores)")
    early = s.t < 27.0
    for label, t_from, fc in REPLAYS:
        yh = (replay(s, angle, law, t_from) if fc is None else
              replay(s, angle, law, t_from, coulomb=fc, viscous=0.0))
        whole, first = fit_percent(angle, yh), fit_percent(angle[early], yh[early])
        on = s.t >= t_from - 1e-9
        print(f"  {label:62s} {whole:6.1f} {first:6.1f} {fit_percent(angle[on], yh[on]):6.1f}")


def lift_off(s: Surface, law: dict) -> dict[str, float]:
    """When the beam leaves its start pose: the time (s), the thrust then (N m) and its
    fraction of the final thrust, and the swing law's G at the start pose (linear
    extension of its lowest segment, N m): what gravity and springs alone would hold."""
    i = int(np.argmax(s.free & (s.t > 0.0)))
    while i > 0 and s.theta[i - 1] > s.rest + QUANTUM / 2:
        i -= 1
    g_rest = swing_law(law, s.rest)
    return {"t": float(s.t[i]), "thrust": float(s.thrust[i]),
            "fraction": float(s.thrust[i] / s.thrust[-1]), "G_rest": g_rest}


def release_time(t: np.ndarray, angle: np.ndarray, span: float = 0.3) -> tuple[float, float]:
    """The encoder's first count after the start (s), and when the beam really left: the
    rate between successive counts (a quantum over their interval) over ``span`` s from
    the second count, fitted by a line and taken back to zero (s)."""
    counts = np.round((angle - angle[0]) / QUANTUM).astype(int)
    moves = np.flatnonzero(np.diff(counts) != 0) + 1
    first, second = t[moves[0]], t[moves[1]]
    tm = t[moves[(t[moves] >= second) & (t[moves] <= second + span)]]
    rate = QUANTUM / np.diff(tm)
    slope, icpt = np.polyfit(0.5 * (tm[1:] + tm[:-1]), rate, 1)
    return float(first), float(-icpt / slope)


def release_torque(s: Surface, angle: np.ndarray, t_left: float,
                   span: float = 0.3) -> tuple[float, float]:
    """J theta'' just after the beam leaves (a parabola fitted to the encoder angle over
    ``span`` s from ``t_left``, N m), and how much the thrust grew over the ``span`` s
    before (N m): the net torque a hinge law would have had to hold the moment before."""
    m = (s.t >= t_left) & (s.t <= t_left + span)
    acc = 2.0 * np.polyfit(s.t[m] - t_left, angle[m], 2)[0]
    before = int(np.argmin(np.abs(s.t - (t_left - span))))
    at = int(np.argmin(np.abs(s.t - t_left)))
    return float(s.inertia * acc), float(s.thrust[at] - s.thrust[before])


def weight_difference(law8: dict, s4: Surface, span: tuple[float, float] = (2.0, 6.5),
                      band: tuple[float, float] = (-0.84, -0.03)) -> dict[str, tuple]:
    """The weighted beam's rise against the unweighted surface plus a rigid point weight.
    Along the 4 V rise in ``band`` (rad from level, where the 8 V surface is measured), R
    low-passed over 0.85 s (its 2-3 Hz ripple out) less the 8 V swing's viscous term, minus
    the 8 V line (its knots' straight-line fit, extended): D(theta). A rigid weight gives
    D = a cos(theta) + b sin(theta), plus a constant if kT is off (thrusts differ). Each
    entry: (coefficients N m, amplitude N m, residual RMS N m); D's own RMS under 'D'."""
    h = float(np.median(np.diff(s4.t)))
    low = savgol_filter(s4.r, int(round(0.85 / h)) | 1, 1)
    m = ((s4.t > span[0]) & (s4.t < span[1]) & (s4.theta > band[0]) & (s4.theta < band[1]))
    th = s4.theta[m]
    line = np.polyfit(law8["knots"], law8["G"], 1)
    d = low[m] - law8["coef"][0] * s4.rate[m] - np.polyval(line, th)
    out = {"D": (float(d.std()),)}
    for name, cols in (("a cos + b sin", [np.cos(th), np.sin(th)]),
                       ("a cos + b sin + const", [np.cos(th), np.sin(th), np.ones_like(th)])):
        c, _, rms = lstsq_se(np.column_stack(cols), d)
        out[name] = (c, float(np.hypot(c[0], c[1])), rms)
    return out


def _mn(x: float) -> str:
    return f"{1e3 * x:8.2f}"


def print_log(log: Log, s: Surface, angle: np.ndarray) -> dict:
    """Print one log's tables (``angle``: the log's raw angle from level, rad); returns the
    swing fit and the window laws."""
    print(f"\n## {log.tag}: {log.file}  (rest {s.rest:+.3f} rad from level, J {s.inertia:.4f}"
          f" kg m^2; R's quantisation floor {_mn(s.floor).strip()} mN m)")
    print("\nsurface R (mN m) over (theta from level, theta'): cells with >= 25 samples")
    print("  theta   rate      R   count")
    for th, v, r, n in binned_surface(s):
        print(f"  {th:+.2f}  {v:+.2f} {_mn(r)}  {n:6d}")
    fit = swing_fit(s, *log.swing)
    print(f"\nswing {log.swing[0]:g}-{log.swing[1]:g} s: R = G(theta) + F(theta')")
    for name, f in fit.items():
        terms = ", ".join(f"{c:.3e} +- {e:.1e}" for c, e in zip(f["coef"], f["se"], strict=True))
        print(f"  {name:18s} F coefficients {terms}; residual RMS {_mn(f['rms']).strip()} mN m")
    f = fit["viscous"]
    print("  G (viscous fit):  theta " + " ".join(f"{k:+.3f}" for k in f["knots"]))
    print("                 G mN m " + " ".join(f"{1e3 * g:6.2f}" for g in f["G"]))
    print("      slope N m/rad between " + " ".join(
        f"{d:.4f}" for d in np.diff(f["G"]) / np.diff(f["knots"])))
    laws = window_laws(s, log.swing[0], log.late[1])
    print("\nequivalent-linear law per 6 s window (k N m/rad, c mN m s/rad; the Coulomb Fc mN m"
          " and the quadratic drag cd N m s^2 that give that c at that amplitude)")
    print("   from  centre      A       k       c      Fc      cd   rms mN m")
    for r in laws:
        print(f"  {r['t']:5.1f}  {r['centre']:+.3f}  {r['A']:.3f}  {r['k']:.4f} {_mn(r['c'])}"
              f" {_mn(r['Fc'])}  {r['cd']:.4f} {_mn(r['rms'])}")
    mem = memory_split(s, log)
    print(f"\nmemory: dR/dtheta within {log.band} rad of {mem['centre'][0]:+.3f} rad")
    for name in ("early", "late"):
        k, e, v = mem[name]
        print(f"  {name:5s} {k:.4f} +- {e:.4f} N m/rad (rate RMS {v:.3f} rad/s)")
    lo = lift_off(s, f)
    first, left = release_time(s.t, angle)
    print(f"\nthe encoder's first count at {first:.3f} s; the beam's rate, taken back to zero,"
          f" leaves at {left:.2f} s (calibrate --start)")
    jacc, grew = release_torque(s, angle, left)
    print(f"  J theta'' over the next 0.3 s {_mn(jacc).strip()} mN m; the thrust grew"
          f" {_mn(grew).strip()} mN m over the 0.3 s before")
    print(f"lift-off at {lo['t']:.2f} s: thrust {_mn(lo['thrust']).strip()} mN m"
          f" ({100 * lo['fraction']:.0f} % of final); the swing law's G at the start pose"
          f" {_mn(lo['G_rest']).strip()} mN m")
    print("along the rise: R beyond the swing law (mN m)")
    print("     t   theta    rate   thrust       R  excess")
    for tt, x, v, tq, r, ex in rise_excess(s, f, log.swing[0]):
        print(f"  {tt:4.1f}  {x:+.3f}  {v:+.3f} {_mn(tq)} {_mn(r)} {_mn(ex)}")
    if np.isfinite(lo["G_rest"]):
        fp = first_passage(s, f)
        print("\nrising through -0.13..-0.06 rad from level above 0.1 rad/s: R beyond the swing"
              " law, first passage / later (and what c rate^1, ^2, ^4 from the first predict)")
        for name in ("first", "later"):
            ex, v, n, pred = fp[name]
            laws = " / ".join(_mn(x).strip() for x in pred)
            print(f"  {name:5s} excess {_mn(ex).strip()} mN m at {v:.3f} rad/s ({n} samples);"
                  f" predicted {laws} mN m")
        print_replays(s, angle, f)
    return {"fit": fit, "laws": laws}


def figure(path: Path, surfaces: list[tuple[Log, Surface]]) -> None:
    """R over theta, coloured by theta', for each log (needs matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(surfaces), figsize=(6 * len(surfaces), 4.5))
    for ax, (log, s) in zip(np.atleast_1d(axes), surfaces, strict=True):
        m = s.free
        sc = ax.scatter(s.theta[m], 1e3 * s.r[m], c=s.rate[m], s=1, cmap="coolwarm",
                        vmin=-0.5, vmax=0.5)
        ax.set_xlabel("theta from level (rad)")
        ax.set_ylabel("R = T - J theta'' (mN m)")
        ax.set_title(f"unit D, {log.tag}")
        fig.colorbar(sc, ax=ax, label="theta' (rad/s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--params", default=str(UNIT_D), help="kT, the arm and J from this file")
    ap.add_argument("--window", type=float, default=0.35, help="Savitzky-Golay window, s")
    ap.add_argument("--figure", type=Path, help="write the surface plot here (matplotlib)")
    args = ap.parse_args(argv)
    p = load_params(args.params)
    kt_arm, inertia = p.thrust_pitch * p.rotor_arm_pitch, pitch_inertia(p)
    print(f"kT arm {kt_arm:.4e} N m s^2, J {inertia:.4f} kg m^2 ({args.params}),"
          f" window {args.window} s")
    done, laws = [], []
    for log in LOGS:
        cols = read_log(args.data / log.file)
        s = reduce_log(cols, args.window, kt_arm, inertia)
        laws.append(print_log(log, s, cols["pitch_angle"] + s.rest)["fit"]["viscous"])
        done.append((log, s))
    wd = weight_difference(laws[0], done[1][1])
    print("\nthe 4 V rise less the 8 V surface, -0.84..-0.03 rad (R low-passed 0.85 s):"
          f" RMS {_mn(wd['D'][0]).strip()} mN m; a rigid 11.74 g weight gives a sinusoid")
    for name in ("a cos + b sin", "a cos + b sin + const"):
        c, amp, rms = wd[name]
        print(f"  {name:22s} amplitude {_mn(amp).strip()} mN m (radius"
              f" {amp / (0.01174 * 9.81):.3f} m), residual RMS {_mn(rms).strip()} mN m")
    if args.figure:
        figure(args.figure, done)


if __name__ == "__main__":
    main()
