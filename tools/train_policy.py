"""Train a small policy on ``heli2dof/Heli2DOF-v0`` with stable-baselines3 (CPU).

The example of the README: PPO with a 2x64 MLP on the paper preset, the agent at 100 Hz
(``frame_skip=10``), per-reset initial-state noise, a wall-clock budget. It saves the
policy (``--out``, a stable-baselines3 ``.zip``) for ``tools/env_baselines.py --policy``.
Not part of CI.

    pip install torch==2.13.0 && pip install ".[train]"
    python tools/train_policy.py --minutes 15 --out runs/ppo-heli2dof.zip
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import numpy as np

#: The environment the example trains on (the evaluation in tools/env_baselines.py uses the
#: same keywords with the full 25 s episode and no noise).
TRAIN_ENV_KWARGS = {"params": "paper", "frame_skip": 10, "episode_s": 10.0,
                    "reset_noise_scale": 0.01}

log = logging.getLogger("train_policy")


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    """The options, every one checked before torch is imported and training starts (one
    error line, status 2): a bad ``--out`` failed only when the trained policy was saved."""
    from twin.cli.parsing import (
        CommandError,
        Parser,
        check_writable,
        non_negative_int,
        positive_int,
        positive_number,
    )

    p = Parser(prog="train_policy", description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--minutes", type=positive_number, default=15.0, help="wall-clock budget")
    p.add_argument("--max-steps", type=positive_int, default=5_000_000, help="env-step cap")
    p.add_argument("--n-envs", type=positive_int, default=4, help="parallel envs (PPO)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/ppo-heli2dof.zip"),
                   help="the saved policy, a stable-baselines3 .zip")
    args = p.parse_args(argv)
    if args.out.suffix != ".zip":
        p.error(f"--out {args.out}: must end in .zip (stable-baselines3 saves a zip file)")
    try:
        check_writable(args.out, "--out", kind="zip")
    except CommandError as exc:
        p.error(str(exc))
    return args


def main(argv: list[str] | None = None) -> int:
    args = _arguments(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import twin.envs  # noqa: F401  (registers the id)
    from twin.envs import ENV_ID

    torch.set_num_threads(1)

    class Budget(BaseCallback):
        """Stop at the wall-clock budget; log the mean episode return now and then."""

        def __init__(self, seconds: float) -> None:
            super().__init__()
            self.deadline = time.monotonic() + seconds
            self.next_log = time.monotonic() + 60.0

        def _on_step(self) -> bool:
            now = time.monotonic()
            if now >= self.next_log:
                self.next_log = now + 60.0
                buf = self.model.ep_info_buffer
                if buf:
                    log.info("%d steps: mean return %.3f, mean length %.0f", self.num_timesteps,
                             np.mean([e["r"] for e in buf]), np.mean([e["l"] for e in buf]))
            return now < self.deadline

    n_envs = args.n_envs if args.algo == "ppo" else 1
    venv = make_vec_env(ENV_ID, n_envs=n_envs, seed=args.seed, env_kwargs=TRAIN_ENV_KWARGS)
    policy_kwargs = {"net_arch": [64, 64]}
    if args.algo == "ppo":
        model = PPO("MlpPolicy", venv, n_steps=1024, batch_size=256, gamma=0.99,
                    policy_kwargs=policy_kwargs, seed=args.seed, device="cpu", verbose=0)
    else:
        model = SAC("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=args.seed,
                    device="cpu", verbose=0)
    t0 = time.monotonic()
    model.learn(total_timesteps=args.max_steps, callback=Budget(60.0 * args.minutes))
    wall = time.monotonic() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(f"{args.algo}: {model.num_timesteps} env steps in {wall / 60:.1f} min "
          f"({model.num_timesteps / wall:.0f} steps/s); saved {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
