"""How well a fit determines each parameter, and so what counts as *identified*.

Three things can make a fitted value wrong although the fit is excellent:

* **Noise, seen through correlated residuals.** Output-error residuals are not white: a
  model slightly off leaves a residual that drifts for as long as the dynamics remember,
  and the encoder's quantisation adds a staircase. The Gauss-Newton covariance
  ``sigma^2 (J^T J)^-1`` assumes independent samples and is then optimistic by the
  residual's correlation time. Here each log's axis gets its integrated autocorrelation
  time ``tau`` (``1 + 2 sum rho_k`` over the initial positive sequence; Geyer 1992,
  *Stat. Sci.* 7(4)), so its effective sample size is ``N / tau``, and the covariance is
  the inverse of ``sum_s J_s^T J_s / (tau_s sigma_s^2)``.
* **A held value that is wrong.** A preset's number may be a quarter off the rig's, and
  the fitted parameters then compensate for it. The linearised compensation is not
  trustworthy inside near-collinear groups (it picks one of many nearly equal ways), so
  the caller repeats the fit with each held value moved by :data:`HELD_UNCERTAINTY` and
  passes the shifts in.
* **A fit that stopped short**: the remaining Gauss-Newton step.

A parameter's *budget* is ``(1.96 sd + held-value shift + |step|) / |value|``; it counts
as identified only if the budget stays under :data:`BUDGET_MAX`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["BUDGET_MAX", "HELD_UNCERTAINTY", "Determination", "correlation_time",
           "determine"]

#: Largest relative budget (95 % half-width + held-value shift + remaining step) of a
#: parameter reported as identified. Half the 5 % a lab would call "recovered", leaving
#: the other half to what the linearisation misses.
BUDGET_MAX = 0.025
#: Relative error assumed for every held base value (a preset's number against a rig's).
HELD_UNCERTAINTY = 0.25


def correlation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time of a series, in samples (1 for white noise).

    ``1 + 2 sum_k rho_k`` over the lags before the autocorrelation ``rho`` first turns
    negative (the initial positive sequence), computed with an FFT.

    Parameters
    ----------
    r
        (N,) series (residuals of one log's axis).
    """
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    n = len(r)
    if n < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf = acf / acf[0]
    neg = np.flatnonzero(acf[1:] <= 0.0)
    k0 = int(neg[0]) + 1 if len(neg) else n
    return float(min(n, max(1.0, 1.0 + 2.0 * float(np.sum(acf[1:k0])))))


@dataclass(frozen=True)
class Determination:
    """How well the fit determines each fitted parameter (physical units).

    Attributes
    ----------
    names
        The fitted parameters.
    values
        Their fitted values.
    sd
        Standard deviations from the logs' noise at their effective sample size.
    covariance
        Their covariance.
    bias
        How far the fitted value moves when the held values are moved by
        :data:`HELD_UNCERTAINTY`, one at a time, summed over them (absolute).
    step
        The remaining Gauss-Newton step (absolute).
    tau
        Correlation time of each residual segment, samples.
    held
        The held parameters the bias was computed for.
    """

    names: tuple[str, ...]
    values: np.ndarray
    sd: np.ndarray
    covariance: np.ndarray
    bias: np.ndarray
    step: np.ndarray
    tau: tuple[float, ...]
    held: tuple[str, ...]

    @property
    def budget(self) -> np.ndarray:
        """Relative budget ``(1.96 sd + bias + |step|) / |value|`` of each parameter."""
        total = 1.96 * self.sd + self.bias + np.abs(self.step)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.abs(self.values) > 0, total / np.abs(self.values), np.inf)

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of the fitted parameters."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(self.sd, self.sd)

    def ci95(self) -> dict[str, tuple[float, float]]:
        """95 % intervals (the logs' noise and the held values' errors)."""
        return {n: (float(v - 1.96 * s), float(v + 1.96 * s))
                for n, v, s in zip(self.names, self.values, self.sd, strict=True)}

    def identified(self) -> tuple[str, ...]:
        """The parameters whose budget is under :data:`BUDGET_MAX`."""
        return tuple(n for n, b in zip(self.names, self.budget, strict=True)
                     if b <= BUDGET_MAX)

    def describe(self, name: str) -> str:
        """The budget of one parameter, in percent of its value, for the report."""
        i = self.names.index(name)
        v = abs(float(self.values[i])) or 1.0
        return (f"±{100 * 1.96 * self.sd[i] / v:.2g} % (95 %, residual correlation up to "
                f"{max(self.tau, default=1):.0f} samples), held values "
                f"{100 * self.bias[i] / v:.2g} %, remaining step "
                f"{100 * abs(self.step[i]) / v:.2g} %")


def determine(jac: np.ndarray, r: np.ndarray, segments: Sequence[slice],
              floor: np.ndarray, names: Sequence[str], values: np.ndarray,
              scale: np.ndarray, shifts: np.ndarray | None = None,
              held: Sequence[str] = ()) -> Determination:
    """The :class:`Determination` of a fit at its optimum.

    Parameters
    ----------
    jac
        (R, p) Jacobian of the residual in scaled parameters.
    r
        (R,) residual at the optimum.
    segments
        Slices of ``r`` that are one log's axis each (correlated within, independent
        between).
    floor
        (R,) noise-variance floor of each residual (the encoder's q^2/12, weighted).
    names, values, scale
        The fitted parameters, their values (physical) and the scaling (physical =
        scaled * scale).
    shifts
        (p, h) how far (physical, absolute) each fitted parameter moved when the fit was
        repeated with one held value moved by :data:`HELD_UNCERTAINTY`.
    held
        The held parameters of the columns of ``shifts``.
    """
    p = len(names)
    info = np.zeros((p, p))
    grad = np.zeros(p)
    taus = []
    for seg in segments:
        rs, js = r[seg], jac[seg]
        if len(rs) == 0:
            continue
        tau = correlation_time(rs)
        sigma2 = max(float(rs @ rs) / len(rs), float(np.mean(floor[seg])), 1e-300)
        weight = 1.0 / (tau * sigma2)          # effective samples / noise variance
        info += weight * (js.T @ js)
        grad += weight * (js.T @ rs)
        taus.append(tau)
    cov_scaled = np.linalg.pinv(info)
    cov = cov_scaled * np.outer(scale, scale)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    step = -(cov_scaled @ grad) * scale
    bias = np.zeros(p) if shifts is None or not len(held) else np.sum(np.abs(shifts), axis=1)
    return Determination(tuple(names), np.asarray(values, dtype=float), sd, cov, bias, step,
                         tuple(taus), tuple(held))
