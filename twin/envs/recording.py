"""Episodes of the environment as rerun recordings, through the project's recorder.

:class:`RecordEpisodes` streams the run log of each episode (:class:`EpisodeLog`) with
:class:`~twin.recording.recorder.Recorder`, the recorder of ``heli2dof simulate``, so an
episode's ``.rrd`` has the same entity paths, blueprint and 3D rig as a closed-loop run, and
``heli2dof replay`` opens it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym

from twin.envs.episode_log import EpisodeLog
from twin.recording.recorder import Recorder, recorder_for_cli
from twin.run.loop import RunResult

__all__ = ["RecordEpisodes"]

log = logging.getLogger(__name__)


class RecordEpisodes(EpisodeLog):
    """Write episodes to ``directory/<name_prefix>-<NNNN>.rrd``.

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
                 policy_name: str = "policy",
                 episode_trigger: Callable[[int], bool] | None = None) -> None:
        super().__init__(env, policy_name=policy_name)
        self.directory = Path(directory)
        self.name_prefix = name_prefix
        self.episode_trigger = episode_trigger or (lambda i: True)
        self.paths: list[Path] = []
        self._recorder: Recorder | None = None

    def on_start(self) -> None:
        """Open the recording of the new episode (if the trigger says so)."""
        if not self.episode_trigger(self.episode):
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f"{self.name_prefix}-{self.episode:04d}.rrd"
        self._recorder = recorder_for_cli(path, model_params=self.env.unwrapped.plant)
        self._recorder.start(self.meta, self.runlog)
        self.paths.append(path)

    def on_row(self, k: int) -> None:
        """Hand the finished row to the recorder's sender."""
        if self._recorder is not None:
            self._recorder.update(k)

    def on_end(self, result: RunResult) -> None:
        """Send the rest and the outcome; close the file."""
        rec, self._recorder = self._recorder, None
        if rec is None:
            return
        try:
            rec.finish(result)
        except Exception:  # noqa: BLE001  last resort: a failed recording never stops
            # training (rerun, the file system or a bug in the recorder: the traceback says)
            log.exception("finishing the recording of episode %d failed", self.episode)
