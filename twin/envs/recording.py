"""Episodes of the environment as rerun recordings, through the project's recorder.

:class:`RecordEpisodes` fills a :class:`~twin.run.runlog.RunLog` row per environment step
and streams it with :class:`~twin.recording.recorder.Recorder` (the recorder of
``heli2dof simulate``), so an episode's ``.rrd`` has the same entity paths, blueprint and 3D
rig as a closed-loop run, and ``heli2dof replay`` opens it.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import twin
from controllers.base import json_ready
from twin.recording.recorder import recorder_for_cli
from twin.run.loop import RunResult
from twin.run.runlog import ROW_WIDTH, RunLog

__all__ = ["RecordEpisodes"]

log = logging.getLogger(__name__)


class RecordEpisodes(gym.Wrapper):
    """Write every episode to ``directory/<name_prefix>-<NNNN>.rrd``.

    Parameters
    ----------
    env
        A :class:`~twin.envs.heli_env.Heli2DOFEnv` (possibly wrapped).
    directory
        Folder of the recordings (created).
    name_prefix
        File name prefix.
    policy_name
        What drives the episodes, stored as the run's ``controller``.
    episode_trigger
        ``episode_index -> bool``: which episodes to record (default: all).

    Attributes
    ----------
    paths
        The files written so far.
    """

    def __init__(self, env: gym.Env, directory: str | Path, *, name_prefix: str = "episode",
                 policy_name: str = "policy", episode_trigger: Any = None) -> None:
        super().__init__(env)
        self.directory = Path(directory)
        self.name_prefix = name_prefix
        self.policy_name = policy_name
        self.episode_trigger = episode_trigger or (lambda i: True)
        self.paths: list[Path] = []
        self._episode = -1
        self._recorder = None
        self._runlog: RunLog | None = None
        self._pending: tuple[np.ndarray, dict[str, Any]] | None = None
        self._wall0 = 0.0
        self._seed: int | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """Finish the recording of the previous episode and start one for the next."""
        self._finish(stopped_early=False, reason="reset before the episode ended")
        obs, info = self.env.reset(**kwargs)
        self._episode += 1
        self._seed = kwargs.get("seed")
        if self.episode_trigger(self._episode):
            self._start()
            self._pending = (obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step the environment and log the row of the sample the action was taken on."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._runlog is not None and self._pending is not None:
            self._put_row(self._pending, info)
            self._pending = (obs, info)
            if terminated or truncated:
                self._finish(stopped_early=bool(terminated),
                             reason=info.get("stop_reason") or
                             ("completed" if truncated else "terminated"))
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Finish the open recording, then close the environment."""
        self._finish(stopped_early=True, reason="closed before the episode ended")
        super().close()

    # ------------------------------------------------------------------ internals
    def _start(self) -> None:
        env = self.env.unwrapped
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f"{self.name_prefix}-{self._episode:04d}.rrd"
        self._recorder = recorder_for_cli(path, model_params=env.plant)
        self._runlog = RunLog(env.max_episode_steps + 1)
        meta = json_ready({
            "package": "heli2dof", "version": twin.__version__,
            "controller": self.policy_name, "controller_settings": {},
            "plant": env.plant.to_dict(), "nominal": env.nominal.to_dict(),
            "reference": env.reference.describe(), "duration_s": env.episode_s,
            "control_period_s": env.dt, "rig": env.rig_uri, "backlash": env.backlash,
            "seed": self._seed, "k_a": env.k_a, "episode": self._episode,
        })
        self._recorder.start(meta, self._runlog)
        self.paths.append(path)
        self._wall0 = time.perf_counter()

    def _put_row(self, pending: tuple[np.ndarray, dict[str, Any]], after: dict[str, Any]
                 ) -> None:
        """Row k: the sample the action was computed from and the command sent on it."""
        obs, info = pending
        lg = self._runlog
        k = lg.n
        if k >= lg.capacity:
            return
        true = info.get("state_true")
        row = [info["t"], *obs[0:4], *(np.full(4, np.nan) if true is None else true),
               *obs[4:6], *obs[6:8], *obs[8:10], *after["u_d"], *after["u_sent"],
               np.nan, np.nan, *info["tau"]]
        assert len(row) == ROW_WIDTH
        lg.put_step(k, int(info["seq"]), row)
        for name, value in info.get("flags", {}).items():
            lg.flag(name)[k] = bool(value)
        lg.n = k + 1
        self._recorder.update(k)

    def _finish(self, *, stopped_early: bool, reason: str) -> None:
        if self._recorder is None or self._runlog is None:
            return
        lg = self._runlog
        if lg.n and self._pending is not None:
            lg.tau[lg.n - 1] = self._pending[1]["tau"]   # applied during the last step
        result = RunResult(log=lg, steps=lg.n, stopped_early=stopped_early,
                           stop_reason=reason, wall_s=time.perf_counter() - self._wall0,
                           period=self.env.unwrapped.dt)
        try:
            self._recorder.finish(result)
        except Exception as exc:
            log.error("finishing the recording of episode %d failed: %s", self._episode, exc)
        self._recorder, self._runlog, self._pending = None, None, None
