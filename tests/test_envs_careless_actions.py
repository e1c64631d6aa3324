"""An action of the wrong shape or type: one line that says what an action is.

Before: ``env.step([1.0])`` raised numpy's "cannot reshape array of size 1 into shape
(2,)" and ``env.step("x")`` "could not convert string to float: 'x'"; the vector env
"cannot reshape array of size 2 into shape (3,2)".
"""

from __future__ import annotations

import numpy as np
import pytest

from twin.envs.heli_env import Heli2DOFEnv
from twin.envs.vector_env import Heli2DOFVectorEnv


@pytest.mark.parametrize("action, said", [
    ([1.0], "action must have shape (2,) ([Vp, Vy], each in [-1, 1] of action_range), got "
            "shape (1,)"),
    ([0.1, 0.2, 0.3], "got shape (3,)"),
    ("x", "action must be numbers of shape (2,) ([Vp, Vy], each in [-1, 1] of "
          "action_range), got 'x'")])
def test_a_careless_action_is_named(action, said):
    env = Heli2DOFEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError) as caught:
        env.step(action)
    assert said in str(caught.value)
    env.step(np.zeros(2))          # nothing was stepped: the episode goes on
    env.close()


def test_the_vector_env_names_its_shape():
    env = Heli2DOFVectorEnv(num_envs=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(3, 2\) \(one \[Vp, Vy\] "
                                         r"row per rig.*got shape \(2,\)"):
        env.step(np.zeros(2))
    env.step(np.zeros((3, 2)))
    env.close()
