"""Baseline table of ``heli2dof/Heli2DOF-v0``: simple policies and the project's controllers.

Each policy runs whole episodes of the environment (default: the paper scenario, 25 s on
``paper`` from x(0) = 0, backlash on, k_a = 0.1 rad) and is scored twice: by the
environment's own return, and by the figures of ``heli2dof simulate``
(:func:`twin.run.loop.summarize` of the episode's run log). The policies:

- ``zero``: a = 0 (no voltage);
- ``random``: uniform actions from the seeded action space, averaged over ``--episodes``;
- ``lqr``, ``annibocc``: the controllers, through their public ``compute``
  (:class:`twin.envs.policies.ControllerPolicy`), at the environment's step;
- ``--policy FILE.zip``: a stable-baselines3 policy from ``tools/train_policy.py``, on the
  environment it was trained for (``--policy-frame-skip``, default 10).

    python tools/env_baselines.py --policy runs/ppo-heli2dof.zip
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from twin.envs.episode_log import EpisodeLog
from twin.envs.heli_env import Heli2DOFEnv
from twin.envs.policies import ControllerPolicy

DEG = 180.0 / math.pi


def run_episode(env: EpisodeLog, policy: Any, *, seed: int) -> tuple[float, dict[str, Any]]:
    """Return and :func:`~twin.run.loop.summarize` figures of one episode of ``policy``."""
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    ret = 0.0
    while True:
        obs, r, term, trunc, _ = env.step(policy(obs))
        ret += r
        if term or trunc:
            return ret, env.summary()


class RandomPolicy:
    """Uniform actions from the environment's action space, seeded per episode."""

    def __init__(self, env: Any, seed: int) -> None:
        self.space = env.action_space
        self.seed = seed

    def reset(self) -> None:
        self.space.seed(self.seed)
        self.seed += 1

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.space.sample()


class SB3Policy:
    """A saved stable-baselines3 model, deterministic actions."""

    def __init__(self, path: Path) -> None:
        from stable_baselines3 import PPO, SAC

        for cls in (PPO, SAC):
            try:
                self.model = cls.load(str(path), device="cpu")
                break
            except Exception:   # the zip names its class; try the next
                continue
        else:
            raise SystemExit(f"env_baselines: error: {path} is not a PPO or SAC model")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def evaluate(name: str, env: EpisodeLog, policy: Any, seeds: list[int]) -> dict[str, Any]:
    """The table row of ``policy``: mean return, survival and the first episode's figures."""
    runs = [run_episode(env, policy, seed=s) for s in seeds]
    returns = np.array([r for r, _ in runs])
    s = runs[0][1]
    u = env.unwrapped
    return {
        "policy": name,
        "rate_hz": 1.0 / u.dt,
        "return": float(returns.mean()),
        "return_sd": float(returns.std()),
        "survived_s": float(np.mean([rs["duration_s"] for _, rs in runs])),
        "episode_s": u.episode_s,
        "rms_deg": [v * DEG for v in s["rms_error_rad"]],
        "max_deg": [v * DEG for v in s["max_abs_error_rad"]],
        "breaches": s["constraint_breaches"],
        "tv": s["input_total_variation"],
        "episodes": len(seeds),
    }


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""
    head = ("| policy | agent rate | return | survived [s] | RMS err [deg] | max err [deg] "
            "| breaches | TV [V] |\n|---|---:|---:|---:|---|---|---:|---|")
    lines = [head]
    for r in rows:
        ret = f"{r['return']:.3f}" + (f" ± {r['return_sd']:.3f}" if r["episodes"] > 1 else "")
        lines.append(
            f"| {r['policy']} | {r['rate_hz']:.0f} Hz | {ret} | "
            f"{r['survived_s']:.2f} / {r['episode_s']:.0f} | "
            f"{r['rms_deg'][0]:.4f} / {r['rms_deg'][1]:.4f} | "
            f"{r['max_deg'][0]:.4f} / {r['max_deg'][1]:.4f} | {r['breaches']} | "
            f"{r['tv'][0]:.0f} / {r['tv'][1]:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--params", default="paper")
    p.add_argument("--episode-s", type=float, default=25.0)
    p.add_argument("--episodes", type=int, default=5, help="random-policy episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", type=Path, default=None, help="stable-baselines3 .zip")
    p.add_argument("--policy-frame-skip", type=int, default=10)
    args = p.parse_args(argv)

    def make(frame_skip: int, name: str) -> EpisodeLog:
        return EpisodeLog(Heli2DOFEnv(args.params, episode_s=args.episode_s,
                                      frame_skip=frame_skip), policy_name=name)

    rows = []
    env = make(1, "zero")
    rows.append(evaluate("zero", env, lambda obs: np.zeros(2), [args.seed]))
    rows.append(evaluate("random", env, RandomPolicy(env, args.seed),
                         list(range(args.seed, args.seed + args.episodes))))
    for name, label in (("lqr", "LQR+I"), ("annibocc", "ANNIBOCC")):
        policy = ControllerPolicy.for_env(env, name)
        rows.append(evaluate(label, env, policy, [args.seed]))
    if args.policy is not None:
        env10 = make(args.policy_frame_skip, "sb3")
        rows.append(evaluate(f"PPO ({args.policy.name})", env10, SB3Policy(args.policy),
                             [args.seed]))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
