"""twin/plant/equations.py: each structure's inertias are MuJoCo's mass matrix, and the
ideal structure's extended equations are its qacc (issue 22 item 2: one home)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from twin import Twin
from twin.plant import equations
from twin.plant.params import PRESETS

TILTED = PRESETS["quanser-aero"].replace(L=-5e-4, h=0.004, beam_ixx=0.003, beam_tilt=0.2)


@pytest.mark.parametrize("p", [PRESETS["paper"], PRESETS["quanser-heli"].replace(h=0.01),
                               PRESETS["quanser-aero"], PRESETS["quanser-aero2"], TILTED],
                         ids=["paper", "heli+h", "aero", "aero2", "aero-tilted"])
def test_the_inertias_are_mujocos_mass_matrix(p) -> None:
    tw = Twin(p, backlash=False)
    full = np.zeros((tw.model.nv, tw.model.nv))
    pitch, yaw = tw.idx.dof
    for theta in (-0.6, 0.0, 0.45):
        tw.reset(theta)
        mujoco.mj_fullM(tw.model, tw.data, full)
        assert equations.pitch_inertia(p) == pytest.approx(full[pitch, pitch], rel=1e-6)
        assert equations.yaw_inertia(p, theta) == pytest.approx(full[yaw, yaw], rel=1e-6)


def test_the_rate_filter_gain_is_the_twins() -> None:
    p = PRESETS["quanser-heli"]
    tw = Twin(p)
    assert tw._rate_gain == equations.rate_filter_gain(p, tw.control_period)
    assert equations.rate_filter_gain(PRESETS["paper"], 1e-3) == 1.0
    assert equations.rate_filter_gain(p, 1e-3) == pytest.approx(1 - math.exp(-0.1))


def test_the_formula_names_the_structure() -> None:
    assert "beam_iyy" in equations.pitch_inertia_formula(PRESETS["quanser-aero"])
    assert equations.pitch_inertia_formula(PRESETS["paper"]) == "Jp + m (L^2 + h^2)"
