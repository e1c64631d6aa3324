"""What ``heli2dof calibrate`` reports as identified is right: hidden rigs whose every
plant and backlash constant is moved by up to +-25 % (the references m, Jp, Jy excepted),
with a pendulum, bearing friction, backlash on, quantised encoders and sensor noise, fitted
with the DEFAULT selection (no ``--fit``). Every parameter reported identified must lie
within 5 % of the hidden value; a rig where nothing could be identified must say so rather
than report a biased value.

Two rig families:

* the Quanser AERO's structure (``paper`` numbers, the centre of mass a few mm below the
  pitch axis and nearly on it along the arm): the pitch inertia is Jp itself, so the
  pitch constants are identifiable relative to it;
* the ``quanser-heli`` structure (L = 0.186 m): its pitch inertia Jp + m L^2 depends on L,
  the pitch torque scale has a mirror solution, and a 25 % error in the held gear slope
  kappa passes into every gain; the tool must not report those as identified.

The logs are short and at 250 Hz to bound the time; the heavy seeds are marked ``slow``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers.excitation import ExcitationController
from twin.calibration.calibrate import calibrate
from twin.calibration.fit import REFERENCES
from twin.calibration.logs import ExperimentLog
from twin.plant.params import PRESETS, HeliParams
from twin.plant.twin import Twin

RATE = 250.0
TOLERANCE = 0.05
#: The constants a hidden rig moves (all but the references and the terms added below).
MOVED = ("Dp", "Kpp", "Kpy", "L", "h", "Dy", "Kyp", "Kyy", "kappa", "B1", "B2")


def _aero_base() -> HeliParams:
    """A lab's AERO base: the paper's (AERO) numbers, the centre of mass 2.4 mm below the
    pitch axis (Quanser AERO 2 manual, Table 2.2) and 0.4 mm along the arm, 2048-count
    encoders."""
    return PRESETS["paper"].replace(control_rate_hz=RATE, name="aero-250hz", L=0.0004,
                                    h=0.0024, encoder_counts_pitch=2048,
                                    encoder_counts_yaw=2048)


def _heli_base() -> HeliParams:
    return PRESETS["quanser-heli"].replace(control_rate_hz=RATE, name="heli-250hz")


def _hidden(base: HeliParams, seed: int) -> HeliParams:
    rng = np.random.default_rng(seed)
    moved = {n: getattr(base, n) * float(rng.uniform(0.75, 1.25)) for n in MOVED}
    assert not set(moved) & REFERENCES
    if base.h == 0.0:
        moved["h"] = float(rng.uniform(0.005, 0.02))
    torque = abs(base.Kpp) * 10.0          # friction of a few per cent of the thrust
    return base.replace(coulomb_pitch=float(rng.uniform(0.02, 0.06)) * torque,
                        coulomb_yaw=float(rng.uniform(0.02, 0.06)) * abs(base.Kyy) * 10.0,
                        name="hidden", **moved)


def _profile(kind: str, amplitude, offset, seconds: float, seed: int) -> np.ndarray:
    c = ExcitationController(None, 1.0 / RATE, excitation=kind, amplitude=amplitude,
                             offset=offset, seed=seed, clock_s=0.2, hold_s=0.6)
    return np.array([c.compute(k / RATE, np.zeros(4), None).u_d
                     for k in range(int(seconds * RATE))])


def _log(params: HeliParams, lock: str, u: np.ndarray, seed: int,
         noise: float = 3e-4) -> ExperimentLog:
    """The twin's angles under ``u``, with sensor noise and the encoder's quantisation."""
    tw = Twin(params, lock=lock)
    tw.reset(0.0, 0.0)
    y = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        y[k] = tw.state[:2]
        tw.step(uk)
    rng = np.random.default_rng(seed + 1000)
    q = params.encoder_resolution
    y = np.round((y + rng.normal(0.0, noise, y.shape)) / q) * q
    y[:, 1 if lock == "yaw" else 0] = np.nan
    return ExperimentLog(Path(f"{lock}-locked-{seed}.log"), np.arange(len(u)) / RATE, u, y,
                         lock, quantum=q.copy())


def _experiments(hidden: HeliParams, seed: int, seconds: float, yaw: bool,
                 volts: float) -> list[ExperimentLog]:
    u = _profile("steps", (volts, 0.0), (0.0, 0.0), seconds, 3 + seed)
    u += _profile("prbs", (0.3 * volts, 0.0), (0.0, 0.0), seconds, 4 + seed)
    logs = [_log(hidden, "yaw", u, seed)]
    if yaw:
        u2 = _profile("prbs", (0.6 * volts, 0.8 * volts), (0.0, 0.0), seconds, 5 + seed)
        logs.append(_log(hidden, "pitch", u2, seed + 1))
    return logs


def _check(base: HeliParams, seed: int, *, seconds: float, yaw: bool, volts: float,
           min_identified: int) -> dict:
    hidden = _hidden(base, seed)
    logs = _experiments(hidden, seed, seconds, yaw, volts)
    cal = calibrate(logs, base, starts=2, seed=seed)
    s = cal.summary()
    errors = {n: (v["value"] - getattr(hidden, n)) / getattr(hidden, n)
              for n, v in s["parameters"].items() if v["identified"]}
    wrong = {n: f"{100 * e:+.1f} %" for n, e in errors.items() if abs(e) > TOLERANCE}
    assert not wrong, f"seed {seed}: reported identified but off: {wrong}"
    assert len(errors) >= min_identified, (seed, s["parameters"])
    for name, v in s["parameters"].items():         # held ones are the base's, exactly
        if name not in cal.fit.fitted:
            assert v["value"] == v["base"] and not v["identified"] and v["ci95"] is None
    assert all(f >= 95.0 for f in s["fit_percent"].values()), s["fit_percent"]
    return errors


def test_aero_pitch_log_identifies_within_five_percent() -> None:
    """One AERO-like rig, a pitch log with yaw locked, the default selection."""
    _check(_aero_base(), 0, seconds=10.0, yaw=False, volts=14.0, min_identified=1)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_aero_pitch_and_yaw_logs_identify_within_five_percent(seed) -> None:
    _check(_aero_base(), seed, seconds=10.0, yaw=True, volts=14.0, min_identified=0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_heli_rigs_report_nothing_biased_as_identified(seed) -> None:
    """The mirror solution and the held kappa make the heli's gains and damping depend on
    what the logs cannot fix; whatever is reported identified must still be right."""
    _check(_heli_base(), seed, seconds=6.0, yaw=True, volts=9.0, min_identified=0)
