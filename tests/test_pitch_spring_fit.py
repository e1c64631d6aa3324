"""calibrate and the one-sided pitch spring (``pitch_spring``, ``pitch_spring_from``): sets
with and without it run side by side in one log simulation, each its own twin bit for bit,
and the spring is a candidate only on a base that has one and where a log's beam rises above
where it starts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.calibration.fit import bounds_for, candidate_parameters
from twin.calibration.logs import ExperimentLog
from twin.calibration.simulate import LogSimulator
from twin.plant.params import PRESETS
from twin.plant.twin import Twin

AERO = PRESETS["quanser-aero"]
SPRING = ("pitch_spring", "pitch_spring_from")


def _twin_log(params, u) -> ExperimentLog:
    """The twin's own pitch log (yaw locked) of the voltages ``u``."""
    tw = Twin(params, lock="yaw")
    tw.reset(0.0, 0.0)
    y = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        y[k] = tw.state[:2]
        tw.step(uk)
    y[:, 1] = np.nan
    return ExperimentLog(Path("yaw.log"), np.arange(len(u)) * params.control_period, u, y,
                         "yaw")


def _rising_log():
    u = np.zeros((400, 2))
    u[20:, 0] = 14.0
    return u


def test_sets_with_and_without_the_spring_are_each_their_own_twin() -> None:
    sets = [AERO, AERO.replace(pitch_spring=0.04, pitch_spring_from=0.02),
            AERO.replace(pitch_spring=0.04, pitch_spring_from=0.0201),
            AERO.replace(pitch_spring=0.041, pitch_spring_from=0.02)]
    logs = [_twin_log(p, _rising_log()) for p in sets]
    assert np.nanmax(logs[0].y[:, 0]) > 0.05                       # the beam passes 0.02
    sim = LogSimulator(logs[0])
    out = sim.run(sets)
    for i, lg in enumerate(logs):
        assert np.array_equal(out[i][:, 0], lg.y[:, 0]), i
    assert not np.array_equal(out[1][:, 0], out[0][:, 0])


def test_the_spring_is_fitted_only_where_a_log_rises_above_its_angle() -> None:
    lg = _twin_log(AERO, _rising_log())
    top = float(np.nanmax(lg.y[:, 0]))
    names, held = candidate_parameters(
        [lg], AERO.replace(pitch_spring=0.04, pitch_spring_from=0.5 * top), backlash=False)
    assert set(SPRING) <= set(names)
    # a base without the spring keeps none (the presets: no side effect on their fits)
    names, held = candidate_parameters([lg], AERO, backlash=False)
    assert not set(SPRING) & set(names)
    assert "the base has no pitch spring" in held["pitch_spring_from"]
    names, held = candidate_parameters(
        [lg], AERO.replace(pitch_spring=0.04, pitch_spring_from=top + 0.01), backlash=False)
    assert not set(SPRING) & set(names)
    assert "no log's pitch rises above pitch_spring_from" in held["pitch_spring"]
    assert bounds_for("pitch_spring", AERO) == (0.0, 0.1)
    assert bounds_for("pitch_spring_from", AERO) == (AERO.pitch_min, AERO.pitch_max)
