"""The one-sided pitch spring's parameter rules (unit D's files have the spring): a spring too
stiff for the physics step, or one that starts above the upper stop, is a typed error that
names the field, in the dataclass and in a TOML file, before any simulation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twin.errors import SimulationUnstable
from twin.plant.equations import pitch_inertia
from twin.plant.params import ParameterError, load_params, resolve_params
from twin.plant.twin import Twin

ROOT = Path(__file__).resolve().parents[1]
WEIGHT = ROOT / "docs" / "calibration" / "quanser-aero2-unitD-weight.toml"


def _limit(p) -> float:
    """The stiffest spring the rule accepts, N m/rad: J / (4 dt^2)."""
    return pitch_inertia(p) / (4.0 * p.timestep**2)


@pytest.mark.parametrize("k", [1e12, "twice"])
def test_a_spring_too_stiff_for_the_physics_step_is_named(k) -> None:
    p = load_params(WEIGHT)
    k = 2.0 * _limit(p) if k == "twice" else k
    with pytest.raises(ParameterError, match=r"field 'pitch_spring' must be <= J / \(4 dt\^2\)"
                       r" = 5800 N m/rad .*physics timestep"):
        dataclasses.replace(p, pitch_spring=k)


def test_the_stiffest_accepted_spring_simulates_and_the_unchecked_one_does_not() -> None:
    """The bound has a margin: at it the twin steps 2 s at 4 V with the spring acting over the
    whole travel; at 8x it (sqrt(k / J) dt = 1.4, MuJoCo's explicit spring past its
    stable step on this file) the same run diverges, which is what the rule prevents."""
    p = load_params(WEIGHT)
    ok = dataclasses.replace(p, pitch_spring=_limit(p), pitch_spring_from=p.pitch_min)
    twin = Twin(ok, lock="yaw")
    for _ in range(1000):
        twin.step(np.array([4.0, 0.0]))
    assert np.all(np.isfinite(twin.measured))
    stiff = object.__new__(type(p))  # bypass the rule, as the old code did
    stiff.__dict__.update(ok.__dict__)
    object.__setattr__(stiff, "pitch_spring", 8.0 * _limit(p))
    twin = Twin(stiff, lock="yaw")
    with pytest.raises(SimulationUnstable):
        for _ in range(1000):
            twin.step(np.array([4.0, 0.0]))


def test_a_spring_above_the_upper_stop_is_named(tmp_path) -> None:
    p = load_params(WEIGHT)
    with pytest.raises(ParameterError, match=r"field 'pitch_spring_from' must be <= pitch_max"
                       r" = 1.1 rad .*log's frame.*got 3.0"):
        dataclasses.replace(p, pitch_spring_from=3.0)
    # the same from a file: the field is named with the file
    text = WEIGHT.read_text().replace("pitch_spring_from = 0.6683677828353032",
                                      "pitch_spring_from = 1.2")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ParameterError, match=r"bad.toml.*'pitch_spring_from'"):
        load_params(bad)
    # at the stop itself it is accepted (calibrate's box for the field is the pitch travel)
    assert dataclasses.replace(p, pitch_spring_from=p.pitch_max).pitch_spring_from == 1.1


def test_presets_and_published_files_keep_their_springs() -> None:
    for p in (resolve_params("quanser-aero"), resolve_params("quanser-aero2"),
              load_params(WEIGHT), load_params(ROOT / "docs/calibration/quanser-aero2-unitD.toml")):
        assert p.pitch_spring <= _limit(p)
        assert p.pitch_spring_from <= p.pitch_max
