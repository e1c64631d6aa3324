"""Baseline table of ``heli2dof/Heli2DOF-v0``: simple policies and the project's controllers.

Each policy runs whole episodes of the environment (default: the paper scenario, 25 s on
``paper`` from x(0) = 0, backlash on, k_a = 0.1 rad) and is scored twice: by the
environment's own return, and by the figures of ``heli2dof simulate``
(:func:`twin.run.loop.summarize` of the episode's run log). The policies:

- ``zero``: a = 0 (no voltage);
- ``random``: uniform actions from the seeded action space, averaged over ``--episodes``;
- ``lqr``, ``annibocc``: the controllers, through their public ``compute``
  (:class:`twin.envs.policies.ControllerPolicy`), at the environment's step;
- ``--policy FILE.zip``: a stable-baselines3 policy from ``tools/train_policy.py``, asked
  every ``--policy-frame-skip`` periods (the rate it was trained at, default 10: 100 Hz) and
  held in between, so every policy is logged and scored at the 1 kHz control period.

``--param-noise 0.2`` draws a +-20 % plant per episode (the same plants for every policy).

    python tools/env_baselines.py --policy runs/ppo-heli2dof.zip
    python tools/env_baselines.py --policy runs/ppo-heli2dof.zip --param-noise 0.2
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from twin.cli.parsing import (
    Parser,
    finite_float,
    non_negative_int,
    positive_int,
    positive_number,
)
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
        if not Path(path).is_file():
            raise ValueError(f"--policy {path}: no such file")
        try:
            from stable_baselines3 import PPO, SAC
        except ImportError:
            raise ValueError(f"--policy {path}: needs stable-baselines3: pip install "
                             "'.[train]'") from None
        for cls in (PPO, SAC):
            try:
                self.model = cls.load(str(path), device="cpu")
                break
            except Exception:  # noqa: BLE001  stable-baselines3 raises many kinds on a zip
                continue       # saved by the other class: try the next
        else:
            raise ValueError(f"--policy {path}: is not a PPO or SAC model")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


class HeldPolicy:
    """Call ``policy`` every ``every`` steps and hold its action in between.

    A policy trained at ``frame_skip = every`` then runs on the 1 kHz environment with the
    same dynamics (the environment holds the action just so), and its episode is logged,
    and scored, at every control period like the controllers'.
    """

    def __init__(self, policy: Any, every: int) -> None:
        self.policy = policy
        self.every = int(every)
        self._k = 0
        self._action = None

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()
        self._k = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self._k % self.every == 0:
            self._action = self.policy(obs)
        self._k += 1
        return self._action


def evaluate(name: str, env: EpisodeLog, policy: Any, seeds: list[int],
             rate_hz: float | None = None) -> dict[str, Any]:
    """The table row of ``policy`` over episodes seeded ``seeds``.

    Returns mean and spread of the return, mean survival time, mean RMS error, the largest
    error, the number of episodes that ended in a breach and the mean input variation.
    """
    runs = [run_episode(env, policy, seed=s) for s in seeds]
    returns = np.array([r for r, _ in runs])
    sums = [s for _, s in runs]
    u = env.unwrapped
    return {
        "policy": name,
        "rate_hz": 1.0 / u.dt if rate_hz is None else rate_hz,
        "return": float(returns.mean()),
        "return_sd": float(returns.std()),
        "survived_s": float(np.mean([s["duration_s"] for s in sums])),
        "episode_s": u.episode_s,
        "rms_deg": np.mean([s["rms_error_rad"] for s in sums], axis=0) * DEG,
        "max_deg": np.max([s["max_abs_error_rad"] for s in sums], axis=0) * DEG,
        "breaches": sum(s["constraint_breaches"] > 0 for s in sums),
        "tv": np.mean([s["input_total_variation"] for s in sums], axis=0),
        "episodes": len(seeds),
    }


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""
    head = ("| policy | agent rate | return | survived [s] | RMS err [deg] | max err [deg] "
            "| episodes breached | TV [V] |\n|---|---:|---:|---:|---|---|---:|---|")
    lines = [head]
    for r in rows:
        ret = f"{r['return']:.3f}" + (f" ± {r['return_sd']:.3f}" if r["episodes"] > 1 else "")
        lines.append(
            f"| {r['policy']} | {r['rate_hz']:.0f} Hz | {ret} | "
            f"{r['survived_s']:.2f} / {r['episode_s']:g} | "
            f"{r['rms_deg'][0]:.4f} / {r['rms_deg'][1]:.4f} | "
            f"{r['max_deg'][0]:.4f} / {r['max_deg'][1]:.4f} | "
            f"{r['breaches']} / {r['episodes']} | {r['tv'][0]:.0f} / {r['tv'][1]:.0f} |")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    """The tool's options, checked as ``heli2dof``'s are (one error line, status 2)."""
    p = Parser(prog="env_baselines", description=__doc__.splitlines()[0])
    p.add_argument("--params", default="paper")
    p.add_argument("--episode-s", type=positive_number, default=25.0)
    p.add_argument("--episodes", type=positive_int, default=5,
                   help="episodes per policy (seeds --seed, --seed + 1, ...); the nominal "
                        "scenario is deterministic, so only the random policy varies")
    p.add_argument("--param-noise", type=finite_float, default=0.0,
                   help="per-episode relative perturbation of the plant, in [0, 1) (e.g. "
                        "0.2 = +-20 %%)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--policy", type=Path, default=None, help="stable-baselines3 .zip")
    p.add_argument("--policy-frame-skip", type=positive_int, default=10,
                   help="the frame_skip the policy was trained at (it is held that long)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = _parser()
    args = p.parse_args(argv)
    try:   # the environment and the policy file first: a bad one fails before any episode
        env = EpisodeLog(Heli2DOFEnv(args.params, episode_s=args.episode_s,
                                     param_noise=args.param_noise))
        held = (None if args.policy is None
                else HeldPolicy(SB3Policy(args.policy), args.policy_frame_skip))
    except ValueError as exc:   # a parameter set, a setting, the policy file
        p.error(str(exc))
    seeds = list(range(args.seed, args.seed + args.episodes))
    one = seeds if args.param_noise > 0 else seeds[:1]   # deterministic policies, same plant
    rows = [evaluate("zero", env, lambda obs: np.zeros(2), one),
            evaluate("random", env, RandomPolicy(env, args.seed), seeds)]
    for name, label in (("lqr", "LQR+I"), ("annibocc", "ANNIBOCC")):
        rows.append(evaluate(label, env, ControllerPolicy.for_env(env, name), one))
    if held is not None:
        rows.append(evaluate(f"PPO ({args.policy.name})", env, held, one,
                             rate_hz=1.0 / (env.unwrapped.dt * args.policy_frame_skip)))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
