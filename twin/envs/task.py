"""The task both forms of the environment share: plant, reference, bound, timing, reward.

:class:`EnvConfig` is the one configuration of :class:`~twin.envs.heli_env.Heli2DOFEnv` and
:class:`~twin.envs.vector_env.Heli2DOFVectorEnv`: every setting they share, with its default
and meaning, declared once. Both constructors take a ``config`` and/or the same settings as
keywords (``gym.make(ID, params="quanser-heli", frame_skip=10)``), so a new option is one
field here. :class:`Task` is a configuration checked and resolved (parameters loaded, the
reference built, the bound broadcast), and :class:`TaskView` gives an environment the
task's fields as its own attributes (``env.k_a``, ``env.dt``, ...).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from controllers import DEFAULT_K_A, ReferenceGenerator, make_reference
from twin.envs import terms
from twin.hal import Envelope
from twin.plant.params import HeliParams, resolve_params
from twin.run.scenario import PAPER_DURATION_S
from twin.run.takeoff import START_FROM, TAKEOFF_ACCEL_RAD_S2, TAKEOFF_RATE_RAD_S

__all__ = ["EnvConfig", "Task", "TaskView", "SIM_URI"]

#: The HAL URI of the in-process twin (``sim:``, optionally followed by a preset or TOML path).
SIM_URI = "sim:"
#: Most control steps an episode may hold (its env steps times ``frame_skip``): 10 000 s at
#: 1 kHz. The observation bounds sample the reference at every control period of an
#: episode (about 0.8 s per million samples): ``episode_s=1e9`` asked for 7 TiB at reset,
#: ``frame_skip=10**9`` never returned from ``make``, ``episode_s=1e308`` overflowed.
MAX_EPISODE_CONTROL_STEPS = 10**7
#: Reference samples per chunk of the observation bounds' scan (bounded memory).
_PEAK_CHUNK = 10**6


@dataclass(frozen=True)
class EnvConfig:
    """The settings both forms of the environment share (unchecked: :meth:`Task.build`
    checks them and names the bad one).

    Attributes
    ----------
    params
        Plant: a preset name, TOML path or :class:`~twin.plant.params.HeliParams`
        (default ``"paper"``). On a MAVLink rig, the physical rig's parameters.
    nominal
        The nominal parameters a model-based policy may use (``env.unwrapped.nominal``);
        default: ``params``.
    backlash
        Gear slack on the twin (``sim:`` only).
    reference
        A name of :data:`controllers.REFERENCE_NAMES` or a
        :class:`~controllers.references.ReferenceGenerator` (default ``"paper"``).
    k_a
        Output constraint, rad (scalar or [pitch, yaw]; default 0.1 rad, the project's).
    episode_s
        Episode length, s of rig time (default 25 s, the paper's figures); a take-off from
        rest comes before it.
    frame_skip
        Rig control periods per environment step; the action is held over them (default 1).
    action_range
        Volts [Vp, Vy] of an action of +-1 (default: the preset's voltage limits, 150 V per
        channel on a preset without limits).
    param_noise
        Half-width of the relative per-reset perturbation of the plant constants, in
        [0, 1): each is scaled by a factor in ``[1 - param_noise, 1 + param_noise]``, which
        keeps it positive (default 0; ``sim:`` only).
    reset_noise_scale
        Half-width of the uniform per-reset initial-state noise, rad and rad/s (default 0;
        ``sim:`` only).
    rig
        ``"sim:"`` (the twin of ``params``), ``"sim:PRESET"``, or any HAL URI, e.g.
        ``"udpout:127.0.0.1:14560"`` (the single environment only).
    signing_key_file
        MAVLink 2 signing key file for a MAVLink rig.
    start_from
        ``"rest"``: each episode takes off from the pose the rig reports at reset, along the
        transition of :mod:`twin.run.takeoff` (as ``heli2dof simulate --start-from rest``),
        then the reference whole; ``"zero"``: the reference at once. ``None`` (default):
        ``"rest"`` on a HAL rig, ``"zero"`` on ``sim:``, whose episode starts where the
        seeded reset put it (x(0) = 0 plus ``reset_noise_scale``, an initial error on
        purpose). The vector form simulates only, and starts from zero.
    healthy_reward, tracking_weight, barrier_weight, input_variation_weight
        Reward weights (:class:`~twin.envs.terms.RewardWeights`).
    """

    params: str | Path | HeliParams = "paper"
    nominal: str | Path | HeliParams | None = None
    backlash: bool = True
    reference: str | ReferenceGenerator = "paper"
    k_a: Any = DEFAULT_K_A
    episode_s: float = PAPER_DURATION_S
    frame_skip: int = 1
    action_range: tuple[float, float] | None = None
    param_noise: float = 0.0
    reset_noise_scale: float = 0.0
    rig: str = SIM_URI
    signing_key_file: str | Path | None = None
    start_from: str | None = None
    healthy_reward: float = terms.RewardWeights.healthy_reward
    tracking_weight: float = terms.RewardWeights.tracking_weight
    barrier_weight: float = terms.RewardWeights.barrier_weight
    input_variation_weight: float = terms.RewardWeights.input_variation_weight

    @classmethod
    def of(cls, config: EnvConfig | None = None, **settings: Any) -> EnvConfig:
        """``config`` (default: all defaults) with ``settings`` replaced.

        Raises
        ------
        TypeError
            A setting that is not a field, naming it and the known ones.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(settings) - names)
        if unknown:
            raise TypeError(f"unknown environment setting(s) {', '.join(unknown)}; known: "
                            f"{', '.join(sorted(names))}")
        if config is not None and not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {config!r}")
        return dataclasses.replace(config or cls(), **settings)

    @property
    def is_sim(self) -> bool:
        """The rig is the in-process twin (``sim:``)."""
        return self.rig.startswith(SIM_URI)

    @property
    def takes_off(self) -> bool:
        """Episodes take off from the pose the rig reports (see ``start_from``)."""
        return (not self.is_sim) if self.start_from is None else self.start_from == "rest"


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

    #: The configuration it was built from.
    config: EnvConfig

    @classmethod
    def build(cls, config: EnvConfig) -> Task:
        """Check every setting of ``config``; ``sim:PRESET`` in ``rig`` overrides ``params``.

        Raises
        ------
        TypeError, ValueError
            A keyword of the wrong type or outside its range, naming it.
        ParameterError
            A bad parameter set or file.
        """
        c = config
        rig, frame_skip, k_a, episode_s = c.rig, c.frame_skip, c.k_a, c.episode_s
        if not isinstance(rig, str):
            raise TypeError(f"rig must be a HAL URI string, got {rig!r}")
        if c.start_from is not None and c.start_from not in START_FROM:
            raise ValueError(f"start_from must be None or one of {START_FROM}, "
                             f"got {c.start_from!r}")
        spec = rig[len(SIM_URI):] if rig.startswith(SIM_URI) else ""
        plant = resolve_params(spec or c.params)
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
        max_episode_steps = _episode_steps(episode_s, int(frame_skip), period)
        reference = c.reference
        return cls(
            params=plant,
            nominal=plant if c.nominal is None else resolve_params(c.nominal),
            backlash=bool(c.backlash),
            reference=make_reference(reference) if isinstance(reference, str) else reference,
            k_a=k, frame_skip=int(frame_skip), period=period, dt=dt,
            episode_s=float(episode_s),
            max_episode_steps=max_episode_steps,
            action_range=terms.action_range_for(plant, c.action_range),
            param_noise=_below_one("param_noise", c.param_noise),
            reset_noise_scale=_non_negative("reset_noise_scale", c.reset_noise_scale),
            weights=terms.RewardWeights(c.healthy_reward, c.tracking_weight,
                                        c.barrier_weight, c.input_variation_weight),
            envelope=Envelope.for_params(plant, margin=0.0),
            config=c,
        )

    def action_space(self) -> spaces.Box:
        """The action space of one rig: [-1, 1]^2, float32."""
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    @functools.cached_property
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high bounds of one rig's observation (:func:`terms.observation_bounds`):
        the reference sampled at every control period of an episode and, with a take-off,
        the transition's range (pitch within the hinge, yaw within the yaw bound, its rate
        and acceleration limits)."""
        steps = self.max_episode_steps * self.frame_skip
        peaks = np.zeros((3, 2))
        for start in range(0, steps + 1, _PEAK_CHUNK):   # the same samples, in chunks
            k = np.arange(start, min(steps + 1, start + _PEAK_CHUNK))
            peaks = np.maximum(peaks, terms.reference_peaks(
                *self.reference.evaluate(k * self.period)))
        if self.config.takes_off:   # from the rig's pose: pitch within the hinge, yaw any
            peaks[0] = np.maximum(peaks[0], (math.pi / 2, peaks[0, 1] + self.k_a[1]
                                             + terms.YAW_MARGIN_RAD))
            peaks[1] = np.maximum(peaks[1], TAKEOFF_RATE_RAD_S)
            peaks[2] = np.maximum(peaks[2], TAKEOFF_ACCEL_RAD_S2)
        return terms.observation_bounds(peaks, self.k_a)

    def observation_space(self) -> spaces.Box:
        """The observation space of one rig (:mod:`twin.envs.terms`): finite bounds."""
        low, high = self.observation_bounds
        return spaces.Box(low, high, dtype=np.float64)


def _episode_steps(episode_s: float, frame_skip: int, period: float) -> int:
    """The env steps of an episode of ``episode_s`` s (at least 1); ValueError naming
    ``episode_s`` and ``frame_skip`` beyond :data:`MAX_EPISODE_CONTROL_STEPS` control steps."""
    dt = period * frame_skip
    steps = max(1.0, round(episode_s / dt)) if episode_s / dt <= 2.0**62 else math.inf
    if not steps * frame_skip <= MAX_EPISODE_CONTROL_STEPS:
        raise ValueError(
            f"episode_s={episode_s!r} at frame_skip={frame_skip} is "
            f"{steps * frame_skip:.3g} control steps, more than an episode may hold "
            f"({MAX_EPISODE_CONTROL_STEPS:.3g}: {MAX_EPISODE_CONTROL_STEPS * period:g} s at "
            f"{1 / period:g} Hz)")
    return int(steps)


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
    config = property(lambda self: self.task.config, doc="The environment's configuration.")


def _below_one(name: str, value: Any) -> float:
    """A relative perturbation's half-width: in [0, 1), so that every scaled constant stays
    positive (at 1 or more a reset drew a negative inertia and failed)."""
    v = _non_negative(name, value)
    if v >= 1.0:
        raise ValueError(f"{name} must be in [0, 1) (constants scaled by U[1 - f, 1 + f] must "
                         f"stay > 0), got {value!r}")
    return v


def _non_negative(name: str, value: Any) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v
