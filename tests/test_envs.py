"""The Gymnasium environment of the twin: the env contract, determinism, equality with the
Twin, the vector form against single environments, and the same episode over MAVLink."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from _support import ROOT  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from controllers import make_controller, make_reference  # noqa: E402
from twin.envs import ENV_ID  # noqa: E402
from twin.envs.episode_log import EpisodeLog  # noqa: E402
from twin.envs.heli_env import Heli2DOFEnv  # noqa: E402
from twin.envs.policies import ControllerPolicy  # noqa: E402
from twin.envs.vector_env import Heli2DOFVectorEnv  # noqa: E402
from twin.errors import NonFiniteCommand  # noqa: E402
from twin.hal import RigError, open_rig  # noqa: E402
from twin.plant.twin import Twin  # noqa: E402
from twin.run.loop import run_closed_loop, summarize  # noqa: E402
from twin.run.scenario import scenario_k_a  # noqa: E402


def _rollout(env, actions, *, seed):
    """Observations, rewards and end flags of ``env`` under ``actions`` (no autoreset)."""
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards, ends = [], []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        ends.append((term, trunc))
        if term or trunc:
            break
    return np.array(out), np.array(rewards), ends


@pytest.mark.filterwarnings("error:.*observation space (minimum|maximum) value is")
@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_check_env_passes(params) -> None:
    """check_env without a warning on the observation space: every bound is finite."""
    env = Heli2DOFEnv(params, reset_noise_scale=0.01, param_noise=0.1)
    check_env(env, skip_render_check=True)
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    env.close()


@pytest.mark.parametrize("params,start_from", [("paper", "zero"), ("quanser-heli", "zero"),
                                               ("quanser-heli", "rest")])
def test_every_observation_of_an_episode_lies_in_the_space(params, start_from) -> None:
    """Random full-range actions until the episode ends (the breaching step included):
    each observation is inside the finite bounds without being clipped."""
    env = Heli2DOFEnv(params, frame_skip=5, episode_s=3.0, start_from=start_from)
    env.action_space.seed(1)
    space = env.observation_space
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            seen.append(obs)
            done = term or trunc
        seen = np.array(seen)
        assert all(space.contains(o) for o in seen)
        state = np.r_[0:4, 10:12]   # well inside; the reference's entries up to their peak
        assert np.all(np.abs(seen[:, state]) < 0.9 * space.high[state])
        assert np.all(np.abs(seen[:, 4:10]) * 1.01 <= space.high[4:10] * (1 + 1e-12))
    env.close()


def test_vector_env_shares_the_finite_bounds() -> None:
    vec = Heli2DOFVectorEnv(2, params="quanser-heli", episode_s=1.0)
    single = Heli2DOFEnv("quanser-heli", episode_s=1.0)
    np.testing.assert_array_equal(vec.single_observation_space.high,
                                  single.observation_space.high)
    assert np.all(np.isfinite(vec.observation_space.high))
    vec.close()
    single.close()


def test_registered_id_makes_the_env_with_its_keywords() -> None:
    env = gym.make(ENV_ID, params="quanser-heli", frame_skip=10, episode_s=2.0)
    u = env.unwrapped
    assert isinstance(u, Heli2DOFEnv)
    assert u.params.name == "quanser-heli"
    assert u.dt == pytest.approx(0.01)
    assert u.max_episode_steps == 200
    np.testing.assert_array_equal(u.action_range, [24.0, 15.0])   # the preset's limits
    env.close()


def test_fresh_interpreter_makes_the_env_by_module_prefixed_id() -> None:
    code = textwrap.dedent("""
        import gymnasium
        env = gymnasium.make("twin.envs:heli2dof/Heli2DOF-v0")
        obs, info = env.reset(seed=0)
        print(type(env.unwrapped).__name__, obs.shape)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.split() == ["Heli2DOFEnv", "(12,)"]


def test_import_without_gymnasium_names_the_extra() -> None:
    code = "import sys; sys.modules['gymnasium'] = None; import twin.envs"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode != 0
    assert "ModuleNotFoundError" in out.stderr
    assert f'pip install "{ROOT}[rl]"' in out.stderr    # the clone's own, not an index name


def test_seeded_episodes_are_identical_and_seeds_differ() -> None:
    kwargs = dict(params="quanser-heli", param_noise=0.2, reset_noise_scale=0.02,
                  episode_s=0.3)
    actions = np.random.default_rng(3).uniform(-1, 1, size=(300, 2))
    a = _rollout(Heli2DOFEnv(**kwargs), actions, seed=11)
    b = _rollout(Heli2DOFEnv(**kwargs), actions, seed=11)
    c = _rollout(Heli2DOFEnv(**kwargs), actions, seed=12)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2]
    assert not np.array_equal(a[0][0], c[0][0])   # another initial state
    # a second reset without a seed continues the generator: a new draw
    env = Heli2DOFEnv(**kwargs)
    first, _ = env.reset(seed=11)
    second, info = env.reset()
    assert not np.array_equal(first, second)
    assert info["plant"].startswith("quanser-heli~")


@pytest.mark.parametrize("params,frame_skip", [("paper", 1), ("quanser-heli", 3)])
def test_transition_equals_the_twins_without_randomisation(params, frame_skip) -> None:
    env = Heli2DOFEnv(params, frame_skip=frame_skip, k_a=1.0, episode_s=1.0)
    tw = Twin(params)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[0:4], tw.measured)
    ref = make_reference("paper")
    rng = np.random.default_rng(5)
    for k in range(60):
        a = rng.uniform(-1, 1, size=2)
        obs, _, term, trunc, info = env.step(a)
        for _ in range(frame_skip):
            tw.step(a * env.action_range)
        assert not (term or trunc)
        np.testing.assert_array_equal(info["state_true"], tw.state)
        np.testing.assert_array_equal(obs[0:4], tw.measured)
        np.testing.assert_array_equal(info["tau"], tw.tau)
        r = ref((k + 1) * frame_skip * tw.control_period)
        np.testing.assert_array_equal(obs[4:6], r.y_d)
        np.testing.assert_array_equal(obs[10:12], tw.measured[0:2] - r.y_d)


def test_reward_terms_sum_to_the_reward_and_follow_their_weights() -> None:
    env = Heli2DOFEnv("paper", tracking_weight=2.0, barrier_weight=0.0,
                      input_variation_weight=0.5, healthy_reward=3.0)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([0.2, -0.4]))
    terms = [info[k] for k in ("reward_survive", "reward_tracking", "reward_barrier",
                               "reward_input_variation")]
    assert r == pytest.approx(sum(terms))
    assert info["reward_survive"] == pytest.approx(3.0 * env.dt)
    assert info["reward_barrier"] == 0.0
    assert info["reward_input_variation"] == pytest.approx(-0.5 * (0.2 + 0.4))


def test_constraint_breach_terminates_and_disarms() -> None:
    env = Heli2DOFEnv("paper", k_a=0.02)
    env.reset(seed=0)
    for _ in range(2000):
        _, _, term, trunc, info = env.step(np.array([-1.0, 1.0]))
        if term or trunc:
            break
    assert term and not trunc
    assert "output constraint" in info["stop_reason"]
    assert info["reward_survive"] == 0.0
    assert not env.rig.armed
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_truncation_at_episode_length() -> None:
    env = Heli2DOFEnv("quanser-heli", episode_s=0.05, k_a=1.0)
    _, rewards, ends = _rollout(env, np.zeros((100, 2)), seed=0)
    assert len(ends) == 50 and ends[-1] == (False, True)


def test_bad_input_gives_clear_errors() -> None:
    env = Heli2DOFEnv("paper")
    env.reset(seed=0)
    with pytest.raises(NonFiniteCommand):
        env.step(np.array([np.nan, 0.0]))
    assert not env.rig.armed
    with pytest.raises(ValueError, match="cannot be randomised"):
        Heli2DOFEnv(rig="udpout:127.0.0.1:9", reset_noise_scale=0.1)
    with pytest.raises(ValueError, match="exceeds the voltage limits"):
        Heli2DOFEnv("quanser-heli", action_range=(30.0, 10.0))
    with pytest.raises(RigError, match="smi:"):
        Heli2DOFEnv(rig="smi:")            # a typo in the URI fails at make(), not at reset()
    with pytest.raises(ValueError, match="frame_skip"):
        Heli2DOFEnv(frame_skip=0)
    with pytest.raises(ValueError, match="k_a"):
        Heli2DOFEnv(k_a=-0.1)
    with pytest.raises(ValueError, match="param_noise"):
        Heli2DOFVectorEnv(2, param_noise=0.1)
    with pytest.raises(ValueError, match="sim:"):
        Heli2DOFVectorEnv(2, rig="udpout:127.0.0.1:9")


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_vector_form_equals_n_single_envs_with_autoreset(params) -> None:
    n = 3
    kwargs = dict(params=params, reset_noise_scale=0.01, k_a=(0.05, 0.0125), episode_s=0.05)
    vec = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                       nthread=2, **kwargs)
    assert isinstance(vec.unwrapped, Heli2DOFVectorEnv)
    singles = [Heli2DOFEnv(**kwargs) for _ in range(n)]
    vobs, _ = vec.reset(seed=100)
    sobs = np.array([e.reset(seed=100 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(vobs, sobs)
    rng = np.random.default_rng(9)
    done = np.zeros(n, dtype=bool)
    ended = {"terminated": 0, "truncated": 0}
    for _ in range(400):
        # yaw biased per rig, so that some episodes end by a breach and some by time
        actions = np.clip(rng.uniform(-1, 1, size=(n, 2)) + [[0, 0.8], [0, 0], [0, -0.8]],
                          -1, 1)
        vobs, vrew, vterm, vtrunc, _ = vec.step(actions)
        for i, e in enumerate(singles):
            if done[i]:               # NEXT_STEP autoreset: this step only resets
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(actions[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == r
            assert (vterm[i], vtrunc[i]) == (te, tr)
            done[i] = te or tr
            ended["terminated"] += te
            ended["truncated"] += tr
    assert ended["terminated"] > 0 and ended["truncated"] > 0   # both paths exercised
    vec.close()


def test_vector_form_takes_off_from_rest_as_n_single_envs() -> None:
    """start_from='rest' (issue 23: every env starts from the pose the rig reports): each
    rig of the vector form follows its own take-off from its reset pose, then the scenario,
    and equals a single environment with the same seed and actions, bit for bit, through
    the take-off, its end, truncation, a breach and the autoreset."""
    n, skip = 3, 10
    kwargs = dict(params="quanser-heli", start_from="rest", reset_noise_scale=0.03,
                  episode_s=0.3, frame_skip=skip)
    vec = Heli2DOFVectorEnv(n, nthread=2, **kwargs)
    singles = [Heli2DOFEnv(**kwargs) for _ in range(n)]
    policies = [ControllerPolicy.for_env(e, "pid") for e in singles]
    vobs, vinfo = vec.reset(seed=7)
    sinfo = []
    for i, e in enumerate(singles):
        o, info = e.reset(seed=7 + i)
        np.testing.assert_array_equal(vobs[i], o)
        sinfo.append(info["takeoff_s"])
        policies[i].reset()
    np.testing.assert_array_equal(vinfo["takeoff_s"], sinfo)
    assert np.all(vec.takeoff_steps >= 1000) and np.all(vec.takeoff_steps % skip == 0)
    np.testing.assert_allclose(vobs[:, 4:6], vobs[:, 0:2], atol=1e-12)  # it starts there
    done = np.zeros(n, dtype=bool)
    ended = {"terminated": 0, "truncated": 0}
    for k in range(500):   # a take-off of 4.2 s here (the reference starts moving)
        actions = np.array([policies[i](vobs[i]) for i in range(n)])
        if k > 50:   # rig 2 pushed off its reference during its take-off: a breach
            actions[2] = [1.0, 1.0]
        vobs, vrew, vterm, vtrunc, _ = vec.step(actions)
        for i, e in enumerate(singles):
            if done[i]:               # NEXT_STEP autoreset: this step only resets
                o, _ = e.reset()
                policies[i].reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(actions[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == r
            assert (vterm[i], vtrunc[i]) == (te, tr)
            done[i] = te or tr
            ended["terminated"] += te
            ended["truncated"] += tr
    assert ended["terminated"] > 0 and ended["truncated"] > 0   # both paths exercised
    vec.close()


def test_controller_policy_equals_the_closed_loop_run() -> None:
    env = Heli2DOFEnv("quanser-heli", episode_s=0.5)
    policy = ControllerPolicy.for_env(env, "lqr")
    obs, _ = env.reset(seed=0)
    policy.reset()
    states = [env._sample.true_state]
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        states.append(info["state_true"])
        if term or trunc:
            break
    assert trunc and not term
    plant = env.params
    ctl = ControllerPolicy.for_env(env, "lqr").controller
    res = run_closed_loop(ctl, open_rig("sim:", params=plant), make_reference("paper"), 0.5)
    n = res.log.n
    np.testing.assert_allclose(np.array(states)[:n], res.log.state_true[:n], atol=1e-12)


def test_episode_log_gives_the_simulate_figures_of_the_closed_loop() -> None:
    env = EpisodeLog(Heli2DOFEnv("paper", episode_s=0.5), policy_name="annibocc")
    policy = ControllerPolicy.for_env(env, "annibocc", rng=np.random.default_rng(0))
    obs, _ = env.reset(seed=0)
    policy.reset()
    while True:
        obs, _, term, trunc, _ = env.step(policy(obs))
        if term or trunc:
            break
    ours = env.summary()
    plant = env.unwrapped.params
    ctl = make_controller("annibocc", plant.model(), plant.control_period,
                          rng=np.random.default_rng(0))
    theirs = summarize(run_closed_loop(ctl, open_rig("sim:", params=plant),
                                       make_reference("paper"), 0.5), scenario_k_a(ctl))
    assert ours["steps"] == theirs["steps"] == 500
    assert ours["constraint_breaches"] == theirs["constraint_breaches"] == 0
    for key in ("rms_error_rad", "max_abs_error_rad", "input_total_variation",
                "max_abs_u_d", "max_abs_tau"):
        np.testing.assert_allclose(ours[key], theirs[key], rtol=1e-9, err_msg=key)


def test_episode_log_counts_the_breach_an_episode_ended_on() -> None:
    env = EpisodeLog(Heli2DOFEnv("paper"))
    env.reset(seed=0)
    while not any(env.step(np.zeros(2))[2:4]):
        pass
    s = env.summary()
    assert s["stopped_early"] and s["constraint_breaches"] == 1
    assert "output constraint" in s["stop_reason"]


@pytest.mark.network
def test_one_episode_over_a_mavlink_lockstep_rig_equals_sim() -> None:
    from twin.hal.loopback import serve_in_thread

    kwargs = dict(params="paper", episode_s=0.3, k_a=1.0)
    actions = np.random.default_rng(2).uniform(-0.5, 0.5, size=(300, 2))
    sim = _rollout(Heli2DOFEnv(**kwargs), actions, seed=0)
    # the rig's wall-clock watchdog (50 ms) is not under test here: on a loaded machine the
    # host can stall longer between two lockstep commands
    with serve_in_thread("paper", lockstep=True, watchdog_s=10.0) as server:
        env = Heli2DOFEnv(rig=f"udpout:127.0.0.1:{server.address[1]}", **kwargs)
        try:
            mav = _rollout(env, actions, seed=0)
            again = _rollout(env, actions, seed=0)   # a second episode on the same link
        finally:
            env.close()
    assert len(mav[2]) == len(sim[2]) == 300 and mav[2][-1] == (False, True)
    np.testing.assert_array_equal(mav[0], sim[0])
    np.testing.assert_array_equal(mav[1], sim[1])
    np.testing.assert_array_equal(again[0], sim[0])


_RENDER = textwrap.dedent("""
    import numpy as np
    from twin.envs.heli_env import Heli2DOFEnv
    from twin.envs.render import RenderUnavailable
    env = Heli2DOFEnv("quanser-heli", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    try:
        img = env.render()
    except RenderUnavailable as exc:
        print("UNAVAILABLE", exc)
    else:
        print("IMAGE", img.shape, img.dtype, int(img.max()))
""")


def _render_in(gl: str) -> str:
    envvars = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    envvars["MUJOCO_GL"] = gl
    out = subprocess.run([sys.executable, "-c", _RENDER], capture_output=True, text=True,
                         timeout=120, env=envvars, check=True)
    return out.stdout.strip()


def test_rgb_array_renders_the_rig_where_egl_exists() -> None:
    out = _render_in("egl")
    if out.startswith("UNAVAILABLE"):
        pytest.skip(f"no EGL context on this machine: {out}")
    assert out.startswith("IMAGE (48, 64, 3) uint8")
    assert int(out.split()[-1]) > 0          # not a black frame


def test_render_without_a_gl_context_raises_a_clear_error() -> None:
    out = _render_in("glfw")                 # glfw needs a display; none is given
    assert out.startswith("UNAVAILABLE")
    assert "MUJOCO_GL=egl" in out


def test_record_episodes_writes_a_recording_replay_reads(tmp_path) -> None:
    from twin.envs.recording import RecordEpisodes
    from twin.recording.replay import load_recording

    env = RecordEpisodes(Heli2DOFEnv("paper", episode_s=0.2), tmp_path, policy_name="lqr")
    policy = ControllerPolicy.for_env(env, "lqr")
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        while True:
            obs, _, term, trunc, _ = env.step(policy(obs))
            if term or trunc:
                break
    env.close()
    assert [p.name for p in env.paths] == ["episode-0000.rrd", "episode-0001.rrd"]
    rec = load_recording(env.paths[0])
    assert rec.meta["controller"] == "lqr" and rec.meta["episode"] == 0
    assert rec.outcome["steps"] == 200 and rec.outcome["stop_reason"] == "completed"
    np.testing.assert_array_equal(rec.steps, np.arange(200))
    assert np.isfinite(rec.signals["/input/pitch:tau"]).all()
    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(env.paths[0])],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr


def test_batch_partial_reset_leaves_the_other_rigs_untouched() -> None:
    from twin.plant.batch import BatchTwin

    bt = BatchTwin("quanser-heli", 3, nthread=1)
    for _ in range(20):
        bt.step(np.tile([10.0, 5.0], (3, 1)))
    before = (bt.state, bt.measured, bt.tau)
    bt.reset(np.array([[0.1, 0.2, 0.0, 0.0]]), ids=[1])
    after = (bt.state, bt.measured, bt.tau)
    for b, a in zip(before, after, strict=True):
        np.testing.assert_array_equal(a[[0, 2]], b[[0, 2]])
    np.testing.assert_array_equal(after[0][1], [0.1, 0.2, 0.0, 0.0])
    np.testing.assert_array_equal(after[2][1], [0.0, 0.0])
    single = Twin("quanser-heli")
    single.reset(0.1, 0.2)
    np.testing.assert_array_equal(after[1][1], single.measured)


def test_baseline_tool_prints_the_table(capsys) -> None:
    from _support import load_tool

    tool = load_tool("env_baselines")
    assert tool.main(["--episode-s", "0.3", "--episodes", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| policy |") and len(lines) == 2 + 4
    rows = {line.split("|")[1].strip(): line for line in lines[2:]}
    assert set(rows) == {"zero", "random", "LQR+I", "ANNIBOCC"}
    assert "0.30 / 0.3 |" in rows["ANNIBOCC"] and "| 0 / 1 |" in rows["ANNIBOCC"]
    assert "| 1 / 1 |" in rows["zero"]          # the zero policy breaches at 0.2 s


def test_both_forms_take_one_configuration_and_refuse_unknown_settings() -> None:
    from twin.envs.task import EnvConfig

    cfg = EnvConfig(params="quanser-heli", frame_skip=2, episode_s=0.2, k_a=0.3)
    single = Heli2DOFEnv(config=cfg, episode_s=0.1)           # a keyword over the config
    vec = Heli2DOFVectorEnv(2, config=cfg, nthread=1)
    assert single.config == EnvConfig.of(cfg, episode_s=0.1)
    assert vec.config == cfg and single.params.name == vec.params.name == "quanser-heli"
    assert single.max_episode_steps == 50 and vec.max_episode_steps == 100
    np.testing.assert_array_equal(single.k_a, vec.k_a)
    vec.close()
    with pytest.raises(TypeError, match="frameskip"):
        Heli2DOFEnv(frameskip=2)
    with pytest.raises(TypeError, match="frameskip"):
        Heli2DOFVectorEnv(2, frameskip=2)
    with pytest.raises(ValueError, match="start_from"):
        Heli2DOFEnv(start_from="level")


def test_an_episode_takes_off_from_the_pose_the_rig_reports() -> None:
    """start_from='rest' (the default on a HAL rig): the episode follows the take-off of
    twin.run.takeoff from the reset's pose, then the reference whole; the summary reports
    the transition apart, as simulate's does."""
    env = EpisodeLog(Heli2DOFEnv("quanser-heli", start_from="rest", reset_noise_scale=0.2,
                                 episode_s=0.3, frame_skip=2))
    policy = ControllerPolicy.for_env(env, "pid")
    obs, info = env.reset(seed=4)
    u = env.unwrapped
    assert info["takeoff_s"] > 1.0 and u.takeoff_steps % 2 == 0
    np.testing.assert_allclose(obs[4:6], obs[0:2], atol=1e-12)   # the reference starts there
    policy.reset()
    steps = 0
    while True:
        obs, _, term, trunc, _ = env.step(policy(obs))
        steps += 1
        if term or trunc:
            break
    assert trunc and not term
    assert steps == (u.takeoff_steps + 300) // 2   # 0.3 s at 1 kHz, 2 periods a step
    s = env.summary()
    assert s["takeoff"]["steps"] == u.takeoff_steps // 2 and s["takeoff"]["completed"]
    assert s["takeoff"]["constraint_breaches"] == 0 and s["steps"] == 150
    assert s["takeoff"]["peak_rate_rad_s"] <= 0.5 + 1e-9


@pytest.mark.network
def test_an_episode_on_a_rig_resting_on_its_stop_takes_off_by_default() -> None:
    from twin.hal.loopback import serve_in_thread
    from twin.plant.params import load_params

    plant = load_params("quanser-heli")
    rest = np.array([plant.rest_pitch, 0.0, 0.0, 0.0])
    with serve_in_thread(plant, lockstep=True, initial_state=rest, watchdog_s=10.0) as server:
        env = EpisodeLog(Heli2DOFEnv("quanser-heli", rig=f"udpout:127.0.0.1:"
                                     f"{server.address[1]}", episode_s=0.2))
        try:
            policy = ControllerPolicy.for_env(env, "pid")
            obs, info = env.reset(seed=0)
            assert abs(obs[0] - plant.rest_pitch) < 1e-2 and info["takeoff_s"] > 2.0
            policy.reset()
            while True:
                obs, _, term, trunc, _ = env.step(policy(obs))
                if term or trunc:
                    break
        finally:
            env.close()
    s = env.summary()
    assert trunc and not term, s["stop_reason"]
    assert s["takeoff"]["completed"] and s["takeoff"]["constraint_breaches"] == 0
    assert s["constraint_breaches"] == 0
