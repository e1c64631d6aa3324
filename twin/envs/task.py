"""The task both forms of the environment share: plant, reference, bound, timing, reward.

:class:`Task` checks and holds the keyword arguments common to
:class:`~twin.envs.heli_env.Heli2DOFEnv` and :class:`~twin.envs.vector_env.Heli2DOFVectorEnv`
(their meaning is documented on :class:`~twin.envs.heli_env.Heli2DOFEnv`), so that the two
forms cannot drift apart; :class:`TaskView` gives an environment the task's fields as its
own attributes (``env.k_a``, ``env.dt``, ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from controllers import ReferenceGenerator, make_reference
from twin.envs import terms
from twin.hal import Envelope
from twin.plant.params import HeliParams, resolve_params

__all__ = ["Task", "TaskView", "SIM_URI"]

#: The HAL URI of the in-process twin (``sim:``, optionally followed by a preset or TOML path).
SIM_URI = "sim:"


@dataclass(frozen=True, eq=False)
class Task:
    """Checked settings of one task (see :class:`~twin.envs.heli_env.Heli2DOFEnv`)."""

    params: HeliParams
    nominal: HeliParams
    backlash: bool
    reference: ReferenceGenerator
    k_a: np.ndarray
    frame_skip: int
    period: float
    dt: float
    episode_s: float
    max_episode_steps: int
    action_range: np.ndarray
    param_noise: float
    reset_noise_scale: float
    weights: terms.RewardWeights
    #: Episode-end test: the mechanical pitch stops (no margin), so an episode ends before
    #: the safety layer's wider envelope disarms the rig.
    envelope: Envelope

    @classmethod
    def build(cls, *, rig: str, params: str | Path | HeliParams,
              nominal: str | Path | HeliParams | None, backlash: bool,
              reference: str | ReferenceGenerator, k_a: Any, episode_s: float,
              frame_skip: int, action_range: tuple[float, float] | None,
              param_noise: float, reset_noise_scale: float, healthy_reward: float,
              tracking_weight: float, barrier_weight: float,
              input_variation_weight: float) -> Task:
        """Check every keyword; ``sim:PRESET`` in ``rig`` overrides ``params``.

        Raises
        ------
        TypeError, ValueError
            A keyword of the wrong type or outside its range, naming it.
        ParameterError
            A bad parameter set or file.
        """
        if not isinstance(rig, str):
            raise TypeError(f"rig must be a HAL URI string, got {rig!r}")
        spec = rig[len(SIM_URI):] if rig.startswith(SIM_URI) else ""
        plant = resolve_params(spec or params)
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, int | np.integer) \
                or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        k = np.broadcast_to(np.asarray(k_a, dtype=float), (2,)).copy()
        if not np.all(np.isfinite(k)) or np.any(k <= 0):
            raise ValueError(f"k_a must be positive and finite (rad), got {k_a!r}")
        if not (isinstance(episode_s, int | float) and math.isfinite(episode_s)
                and episode_s > 0):
            raise ValueError(f"episode_s must be a positive number of seconds, "
                             f"got {episode_s!r}")
        period = plant.control_period
        dt = period * int(frame_skip)
        return cls(
            params=plant,
            nominal=plant if nominal is None else resolve_params(nominal),
            backlash=bool(backlash),
            reference=make_reference(reference) if isinstance(reference, str) else reference,
            k_a=k, frame_skip=int(frame_skip), period=period, dt=dt,
            episode_s=float(episode_s),
            max_episode_steps=max(1, int(round(episode_s / dt))),
            action_range=terms.action_range_for(plant, action_range),
            param_noise=_non_negative("param_noise", param_noise),
            reset_noise_scale=_non_negative("reset_noise_scale", reset_noise_scale),
            weights=terms.RewardWeights(healthy_reward, tracking_weight, barrier_weight,
                                        input_variation_weight),
            envelope=Envelope.for_params(plant, margin=0.0),
        )

    def action_space(self) -> spaces.Box:
        """The action space of one rig: [-1, 1]^2, float32."""
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def observation_space(self) -> spaces.Box:
        """The observation space of one rig (:mod:`twin.envs.terms`)."""
        low, high = terms.observation_bounds()
        return spaces.Box(low, high, dtype=np.float64)


class TaskView:
    """The fields of ``self.task`` as attributes of the environment."""

    task: Task

    params = property(lambda self: self.task.params, doc="The plant's parameters.")
    nominal = property(lambda self: self.task.nominal,
                       doc="The nominal parameters a model-based policy may use.")
    backlash = property(lambda self: self.task.backlash, doc="Gear slack on the twin.")
    reference = property(lambda self: self.task.reference, doc="The reference generator.")
    k_a = property(lambda self: self.task.k_a, doc="Output constraint [pitch, yaw], rad.")
    frame_skip = property(lambda self: self.task.frame_skip,
                          doc="Rig control periods per environment step.")
    period = property(lambda self: self.task.period, doc="Rig control period, s.")
    dt = property(lambda self: self.task.dt, doc="Environment step, s.")
    episode_s = property(lambda self: self.task.episode_s, doc="Episode length, s.")
    max_episode_steps = property(lambda self: self.task.max_episode_steps,
                                 doc="Environment steps of a whole episode.")
    action_range = property(lambda self: self.task.action_range,
                            doc="Volts [Vp, Vy] of an action of +-1.")
    weights = property(lambda self: self.task.weights, doc="The reward weights.")
    envelope = property(lambda self: self.task.envelope, doc="The episode-end envelope.")


def _non_negative(name: str, value: Any) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v
