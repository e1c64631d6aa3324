"""The environment's law, written once for one rig and for a batch of rigs.

Observation, action scaling, reward terms and the end-of-episode tests of
:class:`~twin.envs.heli_env.Heli2DOFEnv` and :class:`~twin.envs.vector_env.Heli2DOFVectorEnv`
are the functions below. Every function takes arrays whose last axis is the signal (a rig is
a batch of one), so both forms compute the same floats.

Observation (12 float64, SI units), :data:`OBSERVATION_FIELDS`:

=====  ================  =========  ==============================================
index  name              unit       bound (:func:`observation_bounds`)
=====  ================  =========  ==============================================
0, 1   theta, psi        rad        pitch: pi/2 (a hinge cannot pass vertical); yaw
                                    (the rig turns freely): the reference's largest
                                    |y_d yaw| + k_a yaw + :data:`YAW_MARGIN_RAD`
2, 3   theta_dot,        rad/s      :data:`RATE_BOUND_RAD_S`
       psi_dot
4, 5   y_d               rad        the reference's largest |value| over the episode
6, 7   yd_dot            rad/s      (sampled at every control period; with a take-off,
8, 9   yd_ddot           rad/s^2    also the transition's: pitch pi/2, yaw as psi, its
                                    rate and acceleration limits), times 1.01
10,11  z1 = y - y_d      rad        the bound of y plus that of y_d; |z1| < k_a while
                                    the episode runs, the step that breaches it ends it
=====  ================  =========  ==============================================

Every bound is finite (the observation space is a Box of finite bounds) and symmetric;
an episode of the twin stays well inside them, and an observation is clipped to them
(:func:`clip_observation`), so that a real rig's reading far outside (a yaw frame turned
by hand between episodes, an encoder glitch) still lies in the space.

The state is the *measured* one (what the rig's encoders report); ``info["state_true"]``
carries the exact state where the rig knows it (the twin).

Action: ``a`` in [-1, 1]^2, the desired voltages ``u_d = a * action_range`` [Vp, Vy]. The
range is the preset's voltage limits, or :data:`UNLIMITED_ACTION_RANGE_V` for a preset
without limits (``paper``).

Reward of one environment step of duration ``dt`` (s), with ``x_i = z1_i / k_a_i``::

    r = dt * (healthy_reward
              - tracking_weight * mean_i x_i^2
              - barrier_weight  * mean_i log(1 / (1 - x_i^2)))
        - input_variation_weight * sum_i |a_i - a_prev_i|

- the first three are rates (per second of rig time), so the return of an episode is a time
  integral and does not depend on ``frame_skip`` to first order;
- the barrier term is the summand of the paper's barrier Lyapunov function V1, eq. (20),
  ``log(k_a^2 / (k_a^2 - z1^2))``: it grows without bound
  as ``|z1| -> k_a``; it is evaluated at ``|x| <= 1 - 1e-6`` so that the reward stays finite;
- the input variation is in normalised units (``sum |Delta a|`` over an episode is the input
  total variation ``sum |Delta u_d| / action_range``); ``a_prev`` is zero at reset;
- ``healthy_reward`` pays for every second inside the constraint. With the default weights
  the cost rate stays below it up to ``|z1| = 0.99 k_a`` (0.8 * 0.98 + 0.02 * 3.9 = 0.86),
  so ending an episode early by a breach is not a way to stop paying the costs;
- the input variation grows with the step rate for a noisy policy, so its default weight
  is small: an exploring policy (|Delta a| of about 1.6 per step at 100 Hz, 1.3 at 1 kHz)
  still earns more by staying inside the constraint than by ending the episode. Raise
  ``input_variation_weight`` to punish chattering harder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.hal.safety import Envelope
from twin.plant.params import HeliParams

__all__ = ["OBSERVATION_FIELDS", "OBS_SIZE", "UNLIMITED_ACTION_RANGE_V", "RewardWeights",
           "RATE_BOUND_RAD_S", "YAW_MARGIN_RAD", "action_range_for", "observation_bounds",
           "reference_peaks", "observe", "clip_observation", "reward_terms",
           "constraint_breached", "envelope_left", "action_array"]


def action_array(action: object, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a float array of ``shape`` (``(2,)``: one rig's [Vp, Vy] in [-1, 1] of
    the action range; ``(N, 2)``: N rigs'), or ``ValueError`` naming the shape expected and
    the one given (numpy's "cannot reshape array of size 1 into shape (2,)" did not say
    what an action is)."""
    what = "[Vp, Vy], each in [-1, 1] of action_range" if len(shape) == 1 else (
        "one [Vp, Vy] row per rig, each in [-1, 1] of action_range")
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numbers of shape {shape} ({what}), got "
                         f"{action!r:.80}") from None
    if a.size != math.prod(shape):
        raise ValueError(f"action must have shape {shape} ({what}), got shape {a.shape}")
    return a.reshape(shape)


#: Names of the observation entries, in order.
OBSERVATION_FIELDS: tuple[str, ...] = (
    "theta", "psi", "theta_dot", "psi_dot", "y_d_pitch", "y_d_yaw", "yd_dot_pitch",
    "yd_dot_yaw", "yd_ddot_pitch", "yd_ddot_yaw", "z1_pitch", "z1_yaw")
OBS_SIZE = len(OBSERVATION_FIELDS)

#: Action range [Vp, Vy] (V) of a preset without voltage limits (``paper``): about twice
#: the pitch hover voltage m g L / Kpp = 68 V of ``paper``, rounded up; it also covers the
#: 141 V peak yaw command of ANNIBOCC on the paper scenario (README, first command).
UNLIMITED_ACTION_RANGE_V = (150.0, 150.0)

#: Bound of the measured pitch and yaw rates, rad/s: ten revolutions a second, an order of
#: magnitude above what either rig reaches (the breach of k_a ends an episode long before).
RATE_BOUND_RAD_S = 20.0 * math.pi
#: How far the yaw bound reaches beyond the reference's range and k_a, rad: a whole turn.
YAW_MARGIN_RAD = 2.0 * math.pi
#: Relative margin on the reference's largest magnitudes in :func:`observation_bounds`.
_REFERENCE_MARGIN = 1.01

#: |z1| / k_a at which the barrier term is evaluated at most (keeps the reward finite).
_BARRIER_X_MAX = 1.0 - 1e-6


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see the module docstring).

    Attributes
    ----------
    healthy_reward
        Paid per second inside the constraint, 1/s.
    tracking_weight
        On the mean of (z1 / k_a)^2 over the two axes, 1/s.
    barrier_weight
        On the mean of log(1 / (1 - (z1 / k_a)^2)), 1/s.
    input_variation_weight
        On sum_i |a_i - a_prev_i| per step (normalised action units).
    """

    healthy_reward: float = 1.0
    tracking_weight: float = 0.8
    barrier_weight: float = 0.02
    input_variation_weight: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("healthy_reward", "tracking_weight", "barrier_weight",
                     "input_variation_weight"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"reward weight {name!r} must be a finite number, "
                                 f"got {value!r}")


def action_range_for(params: HeliParams, action_range: tuple[float, float] | None
                     ) -> np.ndarray:
    """Volts [Vp, Vy] that an action of +-1 asks for.

    Parameters
    ----------
    params
        The plant; its voltage limits are the default range.
    action_range
        Override, V per channel; it may not exceed the preset's limits.

    Raises
    ------
    ValueError
        A range that is not positive and finite, or wider than the preset's limits.
    """
    limits = np.asarray(params.voltage_limits, dtype=float)
    if action_range is None:
        return np.where(np.isfinite(limits), limits, UNLIMITED_ACTION_RANGE_V)
    rng = np.asarray(action_range, dtype=float).reshape(-1)
    if rng.shape != (2,) or not np.all(np.isfinite(rng)) or np.any(rng <= 0):
        raise ValueError(f"action_range must be two positive finite volts [Vp, Vy], "
                         f"got {action_range!r}")
    if np.any(rng > limits):
        raise ValueError(f"action_range {rng.tolist()} V exceeds the voltage limits "
                         f"{limits.tolist()} V of {params.name!r}")
    return rng


def reference_peaks(y_d: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray
                    ) -> np.ndarray:
    """(3, 2) largest |y_d|, |yd_dot|, |yd_ddot| per axis of reference samples (N, 2)."""
    return np.array([np.max(np.abs(v), axis=0) for v in (y_d, yd_dot, yd_ddot)])


def observation_bounds(peaks: np.ndarray, k_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of the observation (see the module docstring), from the
    reference's :func:`reference_peaks` over an episode and the constraint ``k_a`` (rad).

    Raises
    ------
    ValueError
        A reference whose samples are not finite.
    """
    ref = _REFERENCE_MARGIN * np.asarray(peaks, dtype=float)
    if ref.shape != (3, 2) or not np.all(np.isfinite(ref)):
        raise ValueError(f"the reference must be finite over the episode, its largest "
                         f"|y_d|, |yd_dot|, |yd_ddot| are {np.asarray(peaks).tolist()}")
    high = np.empty(OBS_SIZE)
    high[0] = math.pi / 2
    high[1] = ref[0, 1] + float(k_a[1]) + YAW_MARGIN_RAD
    high[2:4] = RATE_BOUND_RAD_S
    high[4:10] = ref.reshape(-1)
    high[10:12] = high[0:2] + high[4:6]
    return -high, high


def clip_observation(obs: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``obs`` (..., 12) clipped in place to the bounds; returns it."""
    return np.clip(obs, low, high, out=obs)


def observe(measured: np.ndarray, y_d: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray,
            out: np.ndarray | None = None) -> np.ndarray:
    """The observation(s) from measured states (..., 4) and reference samples (..., 2)."""
    measured = np.asarray(measured, dtype=float)
    if out is None:
        out = np.empty((*measured.shape[:-1], OBS_SIZE))
    out[..., 0:4] = measured
    out[..., 4:6] = y_d
    out[..., 6:8] = yd_dot
    out[..., 8:10] = yd_ddot
    out[..., 10:12] = measured[..., 0:2] - y_d
    return out


def reward_terms(z1: np.ndarray, k_a: np.ndarray, action: np.ndarray,
                 prev_action: np.ndarray, dt: float, w: RewardWeights
                 ) -> dict[str, np.ndarray]:
    """The signed reward terms of one step; their sum is the reward.

    Parameters
    ----------
    z1
        (..., 2) tracking errors, rad.
    k_a
        (2,) constraint bounds, rad.
    action, prev_action
        (..., 2) this and the previous normalised action.
    dt
        Duration of the environment step, s.
    w
        The weights.

    Returns
    -------
    dict
        ``reward_survive``, ``reward_tracking``, ``reward_barrier``,
        ``reward_input_variation`` (arrays of shape ``z1.shape[:-1]``).
    """
    x = np.asarray(z1, dtype=float) / k_a
    x2 = np.minimum(x * x, _BARRIER_X_MAX**2)
    survive = np.full(x.shape[:-1], dt * w.healthy_reward)
    return {
        "reward_survive": survive,
        "reward_tracking": -dt * w.tracking_weight * np.mean(x * x, axis=-1),
        "reward_barrier": -dt * w.barrier_weight * np.mean(-np.log1p(-x2), axis=-1),
        "reward_input_variation": -w.input_variation_weight
        * np.sum(np.abs(np.asarray(action) - prev_action), axis=-1),
    }


def constraint_breached(z1: np.ndarray, k_a: np.ndarray) -> np.ndarray:
    """True where |z1| >= k_a on either axis (the output constraint of the paper)."""
    return np.any(np.abs(z1) >= k_a, axis=-1)


def envelope_left(states: np.ndarray, envelope: Envelope) -> np.ndarray:
    """True where a state (..., 4) is non-finite or outside ``envelope``.

    The same test as :meth:`twin.hal.safety.Envelope.violation`, over a batch.
    """
    s = np.asarray(states, dtype=float)
    inside = (np.all(np.isfinite(s), axis=-1)
              & (s[..., 0] >= envelope.pitch[0]) & (s[..., 0] <= envelope.pitch[1])
              & (s[..., 1] >= envelope.yaw[0]) & (s[..., 1] <= envelope.yaw[1])
              & (np.abs(s[..., 2]) <= envelope.rate[0])
              & (np.abs(s[..., 3]) <= envelope.rate[1]))
    return ~inside
