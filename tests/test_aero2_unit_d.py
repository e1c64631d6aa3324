"""Unit D (a Quanser AERO 2, pitch only): the published pair of files, one parameter set for
both of its public logs (docs/calibration.md, section 9, "Unit D"). The logs are third-party
data and not in the project: the scoring tests skip when ``../shared/data/aero`` is absent."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from twin.cli.main import main as heli2dof
from twin.plant.params import HeliParams, load_params

ROOT = Path(__file__).resolve().parents[1]
#: ../shared/data/aero beside the project (or beside the worktrees' folder)
DATA = next((p for p in (ROOT.parent / "shared" / "data" / "aero",
                         ROOT.parent.parent / "shared" / "data" / "aero") if p.is_dir()),
            ROOT.parent / "shared" / "data" / "aero")
UNIT_D = ROOT / "docs" / "calibration" / "quanser-aero2-unitD.toml"
WEIGHT = ROOT / "docs" / "calibration" / "quanser-aero2-unitD-weight.toml"
STEP_8V = "dondi_aero2_1dof_step8V_noweight.csv.gz"
STEP_4V = "dondi_aero2_1dof_step4V_weight11g74.csv.gz"
#: what the weight (11.74 g at an offset no document gives) and the log frames may change
#: docs/calibration.md, unit D: both steps through `heli2dof calibrate --score-only`
PITCH_8V, SPEED_8V, PITCH_4V, SPEED_4V = 63.5, 78.4, 83.6, 72.3
WEIGHT_FIELDS = {"m", "L", "h", "Jp", "pitch_min", "pitch_max", "rest_pitch",
                 "pitch_spring_from", "name", "source"}
#: the 8 V log's rest below level, rad: the body accelerometer over its first 0.4 s
REST_8V = -0.844


def test_the_two_unit_d_files_are_one_parameter_set() -> None:
    """The weight file differs from the unit D file only by the weight (mass, centre of mass,
    its inertia about the hinge) and the log frame: every rotor, friction and drag constant is
    shared, so a held-out step of either kind is predicted by the same fit."""
    a, b = load_params(UNIT_D), load_params(WEIGHT)
    differ = {f.name for f in dataclasses.fields(HeliParams)
              if getattr(a, f.name) != getattr(b, f.name)}
    assert differ <= WEIGHT_FIELDS, differ - WEIGHT_FIELDS
    assert b.m - a.m == pytest.approx(0.01174, abs=1e-9)
    # the one-sided spring starts at one angle from level in both frames
    assert a.pitch_spring == b.pitch_spring > 0.0
    assert a.pitch_spring_from + REST_8V == pytest.approx(b.pitch_spring_from, abs=1e-3)


@pytest.mark.slow
@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_unit_d_files_score_both_logs_as_documented(tmp_path) -> None:
    s = tmp_path / "score.json"
    assert heli2dof(["calibrate", str(DATA / STEP_8V), "--params", str(UNIT_D), "--lock", "yaw",
                     "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle,wp=m0_speed_rad_s",
                     "--score-only", "--summary", str(s)]) == 0
    row = json.loads(s.read_text())["logs"][0]
    assert row["pitch"] == pytest.approx(PITCH_8V, abs=0.1)
    assert row["wp"] == pytest.approx(SPEED_8V, abs=0.1)
    # the weight log in the weight file's level frame: its rest is 1.094 rad below level
    assert heli2dof(["calibrate", str(DATA / STEP_4V), "--params", str(WEIGHT), "--lock", "yaw",
                     "--columns",
                     "time=time,Vp=pitch_voltage,theta=pitch_angle@-1.094,wp=m0_speed_rad_s",
                     "--score-only", "--summary", str(s)]) == 0
    row = json.loads(s.read_text())["logs"][0]
    assert row["pitch"] == pytest.approx(PITCH_4V, abs=0.1)
    assert row["wp"] == pytest.approx(SPEED_4V, abs=0.1)


def _fit(y, yh):
    import numpy as np

    return 100.0 * (1.0 - np.linalg.norm(y - yh) / np.linalg.norm(y - y.mean()))


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_8v_step_caps_any_deterministic_model_near_92_percent() -> None:
    """What the 8 V log rules out (docs/calibration.md, unit D): from 27 s its swing of
    0.02-0.04 rad stops decaying and grows once (54 s) and again (75-85 s), as a random
    forcing drives it. A model that is the log itself for the first 27 s and then the best
    single decaying mode (c + a e^(-s t) cos(w t + p), s >= 0, fitted to the rest) scores
    92.4 %; the log delayed by 0.1 s scores 90.7 % against itself. The weight log's bound
    is 99 %: there the structure, not the noise, is what falls short."""
    import numpy as np
    from scipy.optimize import least_squares

    def bound(name: str, t0: float) -> float:
        d = np.genfromtxt(DATA / name, delimiter=",", names=True)
        t, y = d["time"], d["pitch_angle"]
        late = t >= t0
        tt, yy = t[late] - t0, y[late]
        best = None
        for w0 in np.linspace(0.9, 1.4, 6):
            r = least_squares(lambda x: x[0] + x[1] * np.exp(-x[2] * tt)
                              * np.cos(x[3] * tt + x[4]) - yy, [yy.mean(), 0.02, 0.01, w0, 0.0],
                              bounds=([-5, 0, 0, 0.5, -10], [5, 1, 5, 2, 10]))
            best = r if best is None or r.cost < best.cost else best
        yh = y.copy()
        yh[late] = yy + best.fun
        return _fit(y, yh)

    assert bound(STEP_8V, 27.0) == pytest.approx(92.4, abs=0.2)
    assert bound(STEP_4V, 27.0) > 98.5
    y = np.genfromtxt(DATA / STEP_8V, delimiter=",", names=True)["pitch_angle"]
    assert _fit(y, np.r_[np.zeros(50), y[:-50]]) == pytest.approx(90.7, abs=0.1)


def _swing_peaks(name: str, t0: float):
    """Times (s) and amplitudes (rad) of the swing's half-cycle peaks after ``t0``: the
    angle smoothed over 0.5 s, less its 5.5 s running mean."""
    import numpy as np
    from scipy.signal import find_peaks, savgol_filter

    d = np.genfromtxt(DATA / name, delimiter=",", names=True)
    late = d["time"] > t0
    y = savgol_filter(d["pitch_angle"], 251, 2)[late]
    x = y - savgol_filter(y, 2751, 1)
    peaks, _ = find_peaks(np.abs(x), distance=1000)
    return d["time"][late][peaks], np.abs(x[peaks])


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_swing_decays_in_a_straight_line_and_the_weight_logs_late_swing_is_forced() -> None:
    """docs/calibration.md, unit D, "What the best single-log fit misses": the 8 V swing
    loses 0.019 rad per half cycle from 0.20 to 0.05 rad (dry friction: a straight line fits
    the peaks five times closer than an exponential), and the weight log's late swing holds
    0.027 rad for three half cycles, so its small-swing decay is not measurable."""
    import numpy as np

    t, a = _swing_peaks(STEP_8V, 3.0)
    keep = (t > 5.5) & (t < 31.0)
    t, a = t[keep], a[keep]
    assert len(a) == 9 and a[0] == pytest.approx(0.20, abs=0.01)
    assert -np.diff(a).mean() == pytest.approx(0.019, abs=0.001)
    line = a - np.polyval(np.polyfit(t, a, 1), t)
    expo = a - np.exp(np.polyval(np.polyfit(t, np.log(a), 1), t))
    assert np.sqrt(np.mean(expo**2)) > 5.0 * np.sqrt(np.mean(line**2))
    t, a = _swing_peaks(STEP_4V, 7.5)
    assert a[1:4] == pytest.approx([0.0265, 0.0268, 0.0275], abs=0.001)
