"""An episode longer than the env can hold is refused at ``make`` with a ValueError naming
``episode_s`` and ``frame_skip`` and the bound; before, ``episode_s=1e9`` asked numpy for
7 TiB, ``frame_skip=10**9`` never returned from ``make`` and ``episode_s=1e308`` was an
OverflowError."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import twin.envs  # noqa: F401  (registers the id)
from twin.envs import task as task_module
from twin.envs.task import MAX_EPISODE_CONTROL_STEPS


@pytest.mark.parametrize("settings, steps", [
    ({"episode_s": 1e308}, "inf"), ({"episode_s": 1e9}, "1e+12"),
    ({"frame_skip": 10**9}, "1e+09"), ({"episode_s": 10_000.5}, "1e+07")])
def test_too_long_an_episode_is_refused_at_make(settings, steps):
    with pytest.raises(ValueError, match="more than an episode may hold") as caught:
        gym.make("heli2dof/Heli2DOF-v0", **settings)
    text = str(caught.value)
    assert f"is {steps} control steps" in text and "(1e+07: 10000 s at 1000 Hz)" in text
    assert MAX_EPISODE_CONTROL_STEPS == 10**7


def test_the_bounds_scanned_in_chunks_are_the_whole_scan(monkeypatch):
    """The observation bounds of a 25 s episode, scanned 1000 samples at a time, equal the
    one scan of every sample (the same floats)."""
    from twin.envs import terms

    monkeypatch.setattr(task_module, "_PEAK_CHUNK", 1000)
    env = gym.make("heli2dof/Heli2DOF-v0", frame_skip=2).unwrapped
    t = env.task
    steps = t.max_episode_steps * t.frame_skip
    assert steps > 10 * 1000
    peaks = terms.reference_peaks(*t.reference.evaluate(np.arange(steps + 1) * t.period))
    low, high = terms.observation_bounds(peaks, t.k_a)          # the one scan
    space = env.observation_space
    assert np.array_equal(space.low, low) and np.array_equal(space.high, high)
