"""A starting point for the output-error fit by equation error (linear least squares).

Output error is the right criterion but a non-convex one: from a poor start (the paper
preset on a pendulum rig, whose pitch then rests on its stop) it finds nothing. With the
inertias held at their base values, the pitch equation is *linear* in the other constants::

    J theta'' = Kpp tau_p + Kpy tau_y - (m g L) cos(theta) - (m g h) sin(theta)
                - Dp theta' - Cp sgn(theta')

and the yaw equation (pitch locked or slow) in Kyp, Kyy, Dy and Cy. The rates and
accelerations come from a Savitzky-Golay filter of the measured angles (a window of
:data:`WINDOW_S`, which also averages the encoder's quantisation away), tau from the
play operator of eq. (1) with the base's backlash, and the coefficients from a bounded
linear least-squares solve (``scipy.optimize.lsq_linear``). The classic two-step
identification: equation error for the start, output error for the answer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import lsq_linear

from twin.calibration.logs import ExperimentLog
from twin.plant.backlash import play
from twin.plant.equations import pitch_inertia, yaw_inertia
from twin.plant.params import HeliParams

__all__ = ["equation_error_start", "WINDOW_S"]

#: Savitzky-Golay window for the derivatives, s.
WINDOW_S = 0.2


def _derivatives(y: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # imported here: scipy.signal costs about 1.3 s of CPU to import, and a fit of the
    # physical structure never takes the equation-error start
    from scipy.signal import savgol_filter

    n = len(y)
    w = max(5, min(int(round(WINDOW_S / dt)) | 1, n if n % 2 else n - 1))
    return (savgol_filter(y, w, 3), savgol_filter(y, w, 3, deriv=1, delta=dt),
            savgol_filter(y, w, 3, deriv=2, delta=dt))


def equation_error_start(logs: Sequence[ExperimentLog], base: HeliParams,
                         names: Sequence[str], bounds: dict[str, tuple[float, float]]
                         ) -> dict[str, float]:
    """Values for those of ``names`` the linear equations give (the others are left out).

    Parameters
    ----------
    logs
        The experiments.
    base
        Held values (inertias, mass, backlash).
    names
        The parameters being fitted.
    bounds
        The search box of each name (the solve stays inside it).
    """
    mg = base.m * base.g
    rows_p: list[np.ndarray] = []
    rhs_p: list[np.ndarray] = []
    rows_y: list[np.ndarray] = []
    rhs_y: list[np.ndarray] = []
    for lg in logs:
        if lg.n < 20:
            continue
        tau = play(lg.u, base.kappa, base.B1, base.B2)
        tau = np.clip(tau, -base.voltage_limits, base.voltage_limits)
        if 0 in lg.measured_axes and lg.lock != "pitch":
            th, dth, ddth = _derivatives(lg.y[:, 0], lg.period)
            j = pitch_inertia(base)
            # unknowns: Kpp, Kpy, mgL, mgh, Dp, Cp
            rows_p.append(np.column_stack([tau[:, 0], tau[:, 1], -np.cos(th), -np.sin(th),
                                           -dth, -np.tanh(dth / 0.01)]))
            rhs_p.append(j * ddth)
        if 1 in lg.measured_axes and lg.lock != "yaw":
            ps, dps, ddps = _derivatives(lg.y[:, 1], lg.period)
            th0 = lg.initial_state[0]
            j = yaw_inertia(base, th0)
            # unknowns: Kyp, Kyy, Dy, Cy
            rows_y.append(np.column_stack([tau[:, 0], tau[:, 1], -dps, -np.tanh(dps / 0.01)]))
            rhs_y.append(j * ddps)
    out: dict[str, float] = {}
    pitch = (("Kpp", 1.0), ("Kpy", 1.0), ("L", mg), ("h", mg), ("Dp", 1.0),
             ("coulomb_pitch", 1.0))
    yaw = (("Kyp", 1.0), ("Kyy", 1.0), ("Dy", 1.0), ("coulomb_yaw", 1.0))
    for rows, rhs, unknowns in ((rows_p, rhs_p, pitch), (rows_y, rhs_y, yaw)):
        if not rows:
            continue
        a, b = np.concatenate(rows), np.concatenate(rhs)
        free = [i for i, (n, _) in enumerate(unknowns) if n in names]
        if not free:
            continue
        fixed = [i for i in range(len(unknowns)) if i not in free]
        values = [float(getattr(base, n)) * s for n, s in unknowns]
        b = b - a[:, fixed] @ np.array([values[i] for i in fixed]) if fixed else b
        lo = np.array([bounds[unknowns[i][0]][0] * unknowns[i][1] for i in free])
        hi = np.array([bounds[unknowns[i][0]][1] * unknowns[i][1] for i in free])
        col = np.linalg.norm(a[:, free], axis=0)
        col = np.where(col > 0, col, 1.0)
        try:
            sol = lsq_linear(a[:, free] / col, b, bounds=(lo * col, hi * col))
        except ValueError:
            continue
        for k, i in enumerate(free):
            name, scale = unknowns[i]
            out[name] = float(np.clip(sol.x[k] / col[k] / scale, *bounds[name]))
    return out
