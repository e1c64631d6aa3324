"""A rig whose physics blows up ends its episode, truncated, with ``info["unstable"]``
naming why; in the vector form it is auto-reset at the next step (Gymnasium's NEXT_STEP)
and the other rigs step on, their trajectories bit-equal to a run without the failure.

A rig is blown up as in ``tests/test_batch_twin.py``: an infinite joint velocity written
into MuJoCo's data between two steps (MuJoCo warns BADQVEL and resets that rig's data)."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from twin.envs import ENV_ID  # noqa: E402
from twin.envs.heli_env import Heli2DOFEnv  # noqa: E402
from twin.envs.vector_env import Heli2DOFVectorEnv  # noqa: E402

N, STEPS, BLOW_AT = 3, 40, 12


def _vector_run(params, actions, *, blow_at=None, frame_skip=3):
    """obs, reward, terminated, truncated and infos of every step of a 3-rig vector env;
    rig 1 blown up just before step ``blow_at`` (None: never)."""
    vec = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point",
                       nthread=0, params=params, reset_noise_scale=0.01, k_a=1.0,
                       frame_skip=frame_skip)
    obs, _ = vec.reset(seed=100)
    rows = [(obs, np.zeros(N), np.zeros(N, bool), np.zeros(N, bool), {})]
    for k, a in enumerate(actions):
        if k == blow_at:
            vec.unwrapped.batch._batch.bind("qvel")[1, 0] = np.inf
        rows.append(vec.step(a))
    vec.close()
    return rows


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_a_blown_up_rig_is_truncated_reset_and_the_others_are_undisturbed(params) -> None:
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, size=(STEPS, N, 2))
    clean = _vector_run(params, actions)
    blown = _vector_run(params, actions, blow_at=BLOW_AT)     # raised BatchUnstable before
    for (o0, r0, te0, tr0, _), (o1, r1, te1, tr1, _) in zip(clean, blown, strict=True):
        for i in (0, 2):                                      # bit for bit, every step
            np.testing.assert_array_equal(o1[i], o0[i])
            assert (r1[i], te1[i], tr1[i]) == (r0[i], te0[i], tr0[i])
    assert not any(row[2].any() or row[3].any() for row in clean)   # no other episode end
    obs, reward, term, trunc, info = blown[BLOW_AT + 1]
    assert trunc.tolist() == [False, True, False] and not term.any()
    assert info["_unstable"].tolist() == [False, True, False]
    assert info["unstable"].dtype == object and info["unstable"][0] is None
    assert "BADQVEL" in info["unstable"][1]
    np.testing.assert_array_equal(obs[1], blown[BLOW_AT][0][1])    # its last valid one
    assert reward[1] == 0.0 and all(info[k][1] == 0.0 for k in info if k.startswith("rew"))
    for obs, _, term, trunc, info in blown[BLOW_AT + 2:]:
        assert "unstable" not in info and np.isfinite(obs).all()
        assert not (term.any() or trunc.any())
    # the next step autoresets rig 1 from its own generator, as a second episode of the
    # single environment seeded 101; from there it steps as that environment does
    single = Heli2DOFEnv(params, reset_noise_scale=0.01, k_a=1.0, frame_skip=3)
    single.reset(seed=101)
    o, _ = single.reset()
    assert blown[BLOW_AT + 2][1][1] == 0.0
    np.testing.assert_array_equal(blown[BLOW_AT + 2][0][1], o)
    for k in range(BLOW_AT + 2, STEPS):
        o, r, *_ = single.step(actions[k, 1])
        np.testing.assert_array_equal(blown[k + 1][0][1], o)
        assert blown[k + 1][1][1] == r
    single.close()


def test_an_explicit_reset_clears_a_blown_up_rig() -> None:
    """Without stepping through the autoreset: ``reset()`` (all rigs, or the failed one by
    ``reset_mask``) sets the rig anew, and it steps without raising."""
    vec = Heli2DOFVectorEnv(N, nthread=0)
    for options in (None, {"reset_mask": np.array([False, True, False])}):
        vec.reset(seed=0)
        vec.batch._batch.bind("qvel")[1, 0] = np.inf
        trunc = vec.step(np.zeros((N, 2)))[3]
        assert trunc.tolist() == [False, True, False]
        vec.reset(options=options)
        for _ in range(3):
            _, _, term, trunc, info = vec.step(np.zeros((N, 2)))
            assert not (term.any() or trunc.any()) and "unstable" not in info
    vec.close()


def test_single_env_truncates_an_unstable_episode_with_the_reason() -> None:
    env = gym.make(ENV_ID, params="quanser-heli", frame_skip=2)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.2, -0.1]))
    assert "unstable" not in env.step(np.zeros(2))[4]
    last = env.unwrapped._obs.copy()
    env.unwrapped.rig.twin.data.qvel[0] = np.inf          # raised SimulationUnstable before
    obs, reward, term, trunc, info = env.step(np.array([0.2, -0.1]))
    assert trunc and not term
    assert "BADQVEL" in info["unstable"]
    assert info["stop_reason"].startswith("simulation unstable: ")
    assert reward == 0.0 and info["reward_survive"] == 0.0
    np.testing.assert_array_equal(obs, last)
    assert not env.unwrapped.rig.armed                   # disarmed at the episode's end
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset()
    _, _, term, trunc, info = env.step(np.zeros(2))
    assert not (term or trunc) and "unstable" not in info
    env.close()


@pytest.mark.parametrize("noise", [1.0, 5.0])
def test_a_param_noise_that_would_draw_a_negative_plant_is_refused_at_make(noise) -> None:
    """param_noise=5 was taken, and the first reset drew a plant with a negative inertia:
    ParameterError "field 'Jy' must be > 0 (eq. 5), got -0.0286" from inside reset()."""
    with pytest.raises(ValueError, match=r"param_noise must be in \[0, 1\)"):
        Heli2DOFEnv("paper", param_noise=noise)
    env = Heli2DOFEnv("paper", param_noise=0.5)
    for seed in range(5):
        env.reset(seed=seed)
    env.close()
