"""Episodes of the environment as closed-loop run logs.

:class:`EpisodeLog` fills a :class:`~twin.run.runlog.RunLog` with one row per environment
step, in the layout of :func:`twin.run.loop.run_closed_loop` (the sample the action was
taken on, the command, what the safety layer sent, the applied tau), and ends every episode
with a :class:`~twin.run.loop.RunResult`. So :func:`twin.run.loop.summarize` gives an
episode the figures of ``heli2dof simulate``, and the project's recorder can stream it
(:class:`~twin.envs.recording.RecordEpisodes`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np

import twin
from controllers.base import ControlOutput, Reference, json_ready
from controllers.errors import ConstraintBreach
from twin.hal import StateSample
from twin.run.loop import RunResult, summarize
from twin.run.runlog import RunLog

__all__ = ["EpisodeLog"]


class EpisodeLog(gym.Wrapper):
    """Keep the run log of the current episode and the result of the last one.

    Parameters
    ----------
    env
        A :class:`~twin.envs.heli_env.Heli2DOFEnv` (possibly wrapped).
    policy_name
        What drives the episodes (the run's ``controller`` in the metadata).

    Attributes
    ----------
    runlog
        The log of the current (or last) episode.
    result
        The :class:`~twin.run.loop.RunResult` of the last finished episode, else None.
    meta
        The run metadata of the current episode (JSON-ready).
    """

    def __init__(self, env: gym.Env, *, policy_name: str = "policy") -> None:
        super().__init__(env)
        self.policy_name = policy_name
        self.runlog: RunLog | None = None
        self.result: RunResult | None = None
        self.meta: dict[str, Any] = {}
        self.episode = -1
        self._pending: tuple[np.ndarray, dict[str, Any], StateSample] | None = None
        self._wall0 = 0.0
        self._open = False
        self._takeoff_rows = 0

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """End the current episode's log (as stopped early) and start the next one's."""
        if self._open:
            self._end(stopped_early=True, reason="reset before the episode ended")
        obs, info = self.env.reset(**kwargs)
        self.episode += 1
        env = self.env.unwrapped
        self._takeoff_rows = env.takeoff_steps // env.frame_skip
        self.runlog = RunLog(env.max_episode_steps + self._takeoff_rows + 1)
        self.meta = json_ready({
            "package": "heli2dof", "version": twin.__version__,
            "controller": self.policy_name, "controller_settings": {},
            "plant": env.plant.to_dict(), "nominal": env.nominal.to_dict(),
            "reference": env.reference.describe(), "duration_s": env.episode_s,
            "control_period_s": env.dt, "rig": env.rig_uri, "backlash": env.backlash,
            "seed": kwargs.get("seed"), "k_a": env.k_a, "episode": self.episode,
        })
        self._pending = (obs, info, env.last_sample)
        self._wall0 = time.perf_counter()
        self._open = True
        self.on_start()
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step the environment; log the row of the sample the action was taken on."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._open and self._pending is not None:
            self._put_row(self._pending, info)
            self._pending = (obs, info, self.env.unwrapped.last_sample)
            if terminated or truncated:
                self._end(stopped_early=bool(terminated),
                          reason=info.get("stop_reason") or "completed")
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """End the open episode's log, then close the environment."""
        if self._open:
            self._end(stopped_early=True, reason="closed before the episode ended")
        super().close()

    def summary(self) -> dict[str, Any]:
        """:func:`twin.run.loop.summarize` of the last finished episode (after a take-off
        from rest, the scenario's figures, and the transition's under ``takeoff``)."""
        if self.result is None:
            raise RuntimeError("no finished episode yet")
        return summarize(self.result, self.env.unwrapped.k_a)

    # ------------------------------------------------------------------ hooks
    def on_start(self) -> None:
        """Called after ``reset`` with ``runlog`` and ``meta`` of the new episode."""

    def on_row(self, k: int) -> None:
        """Called after row ``k`` of ``runlog`` is written."""

    def on_end(self, result: RunResult) -> None:
        """Called once per episode with its result."""

    # ------------------------------------------------------------------ internals
    def _put_row(self, pending: tuple[np.ndarray, dict[str, Any], StateSample],
                 after: dict[str, Any]) -> None:
        obs, info, sample = pending
        lg = self.runlog
        k = lg.n
        if k >= lg.capacity:
            return
        ref = Reference(obs[4:6].copy(), obs[6:8].copy(), obs[8:10].copy())
        lg.put_step(k, info["t"], sample, ref, ControlOutput(after["u_d"]),
                    after["u_sent"], math.nan, math.nan)
        self.on_row(k)

    def _end(self, *, stopped_early: bool, reason: str) -> None:
        self._open = False
        lg = self.runlog
        if lg.n and self._pending is not None:
            lg.tau[lg.n - 1] = self._pending[1]["tau"]   # applied during the last step
        env = self.env.unwrapped
        error = None
        if stopped_early and self._pending is not None:
            obs, info, _ = self._pending
            z1 = obs[10:12]
            over = np.abs(z1) >= env.k_a
            if over.any():   # the breach the episode ended on (summarize counts it)
                axis = int(np.argmax(over))
                error = ConstraintBreach(axis, float(z1[axis]), float(env.k_a[axis]),
                                         float(info["t"]))
        self.result = RunResult(log=lg, steps=lg.n, stopped_early=stopped_early,
                                stop_reason=reason, wall_s=time.perf_counter() - self._wall0,
                                period=env.dt, meta=self.meta, error=error,
                                takeoff_steps=min(self._takeoff_rows, lg.n),
                                takeoff=env.takeoff_doc)
        self._pending = None
        self.on_end(self.result)
