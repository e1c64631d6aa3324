"""Shared fixtures: presets and seeded generators (no global RNG)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.plant.params import PRESET_NAMES, PRESETS


@pytest.fixture(params=PRESET_NAMES)
def preset(request: pytest.FixtureRequest):
    """Each parameter preset in turn."""
    return PRESETS[request.param]


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, fixed-seed generator per test."""
    return np.random.default_rng(20230613)
