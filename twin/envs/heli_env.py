"""``heli2dof/Heli2DOF-v0``: the 2-DOF helicopter as a Gymnasium environment.

The environment drives any rig of the HAL (:func:`twin.hal.open_rig`): the in-process twin
(``rig="sim:"``) or a MAVLink rig (``rig="udpout:HOST:PORT"``, a served twin or lab
hardware), always behind the safety layer :class:`~twin.hal.safety.SafeRig` (voltage clamp,
envelope, watchdog, explicit arming). The observation, action and reward are the functions
of :mod:`twin.envs.terms`; their layout and units are documented there and below.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from twin.envs import terms
from twin.envs.render import RigRenderer
from twin.envs.task import SIM_URI, EnvConfig, Task, TaskView
from twin.errors import SimulationUnstable, TwinError
from twin.hal import Envelope, EnvelopeBreach, Rig, RigError, StateSample, open_rig
from twin.plant.params import HeliParams
from twin.run.takeoff import TakeOffPlanner

__all__ = ["Heli2DOFEnv"]

log = logging.getLogger(__name__)

#: What a rig's disarm or close may raise at an episode's end (the link may be why it
#: ended): logged. Anything else is a bug and propagates.
_STOP_ERRORS = (RigError, TwinError, OSError)


class Heli2DOFEnv(TaskView, gym.Env):
    """Track a reference with the two rotor voltages of the Quanser 2-DOF helicopter.

    ## Description
    The plant of Zhao et al. (2023), eqs. (4)-(5), with the input backlash of eq. (1) as gear
    slack, in MuJoCo (:class:`twin.plant.twin.Twin`), or a real rig through the HAL. The
    task is the paper's: keep the pitch and yaw errors ``z1 = y - y_d`` inside the output
    constraint ``|z1| < k_a`` while tracking the reference (default: the paper's
    ``y_d = [10 pi sin t / 180, 20 pi sin t / 180]`` rad from ``x(0) = 0``).

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the desired voltages [Vp, Vy] divided by ``action_range``
    (the preset's voltage limits; 150 V per channel on a preset without limits, such as
    ``paper``). Actions outside [-1, 1] are clipped; NaN raises
    :class:`~twin.errors.NonFiniteCommand` and disarms the rig. The safety layer clamps to
    the preset's limits in any case.

    ## Observation Space
    ``Box(float64, (12,))``: measured [theta, psi, theta_dot, psi_dot] (rad, rad/s), the
    reference sample y_d (rad), yd_dot (rad/s), yd_ddot (rad/s^2) and the error z1 (rad);
    layout and bounds in :mod:`twin.envs.terms`: every bound is finite (from the hinge, the
    reference's range over an episode, k_a and a rate bound), and an observation is clipped
    to them. The measurement is what the rig reports (encoder-quantised on
    ``quanser-heli``).

    ## Rewards
    ``r = dt (healthy_reward - tracking_weight mean (z1/k_a)^2 - barrier_weight mean
    log(1/(1 - (z1/k_a)^2))) - input_variation_weight sum |a - a_prev|``; each term is in
    ``info`` (``reward_survive``, ``reward_tracking``, ``reward_barrier``,
    ``reward_input_variation``). See :mod:`twin.envs.terms`.

    ## Info
    ``t`` (episode time, s: periods taken times the period), ``rig_time`` and ``seq`` (the
    rig's timestamp and sequence number), ``state_true`` (exact state on the twin, else
    None), ``tau`` (applied voltages, V), ``u_d`` and ``u_sent`` (commanded and sent after
    the safety layer, V), ``flags`` (armed, saturated, watchdog, ...), ``stop_reason`` and
    the four reward terms; at reset ``initial_state`` and ``plant``. The HAL sample itself
    is ``env.unwrapped.last_sample``.

    ## Starting State
    On ``sim:``, ``x(0) = 0`` (level, at rest, gear at rest) plus, per reset, a uniform draw
    of ``+-reset_noise_scale`` (rad, rad/s) on each state; the plant constants are scaled by
    factors in ``[1 - param_noise, 1 + param_noise]`` per reset
    (:meth:`~twin.plant.params.HeliParams.perturbed`). Both come from the environment's
    seeded generator (``reset(seed=...)``), on ``sim:`` only. A HAL rig starts where it is
    (a real 2-DOF Helicopter rests on its stop at -40.5 deg).

    **Take-off from rest** (``start_from="rest"``, the default on a HAL rig): the episode
    follows the transition of :mod:`twin.run.takeoff` from the pose of the reset's sample to
    the reference's start (a quintic per axis, peak rate 0.5 rad/s and acceleration
    0.35 rad/s^2, at least 1 s; none if the pose is already within 1 mrad), then the
    reference whole; the observation's reference, the error z1 and the constraint all
    follow it, and the episode is longer by the transition (``info["takeoff_s"]`` at
    reset, ``env.unwrapped.takeoff_steps``). ``start_from="zero"`` (the default on
    ``sim:``) starts the reference at once.

    ## Episode End
    - **terminated**: the output constraint is breached (``|z1| >= k_a`` on either axis), or
      the measured state leaves the mechanical pitch stops (during a take-off, which may
      start on a stop: the safety layer's envelope, 2 deg wider), or the safety layer's
      envelope, which disarms the rig; the rig is disarmed at once;
    - **truncated**: after ``episode_s`` seconds of rig time (after the take-off); or, on
      ``sim:``, when the twin's physics fails (a MuJoCo warning such as ``BADQVEL`` or a
      non-finite state, :class:`~twin.errors.SimulationUnstable`): a failure outside the
      task's MDP, so the episode is truncated, not terminated (Gymnasium's ``truncated``: an
      episode ended before a terminal state is reached). That step returns the last valid
      observation, reward 0 (every term), ``info["unstable"]`` (the failure's message; the
      key is present only then) and ``stop_reason`` ``"simulation unstable: ..."``; the rig
      is disarmed and the next ``reset()`` builds a new twin.

    ## Arguments
    params
        Plant (a preset name, TOML path or :class:`~twin.plant.params.HeliParams`), the one
        positional setting.
    config
        An :class:`~twin.envs.task.EnvConfig`: every setting this environment shares with
        the vector form (``params``, ``nominal``, ``backlash``, ``reference``, ``k_a``,
        ``episode_s``, ``frame_skip``, ``action_range``, ``param_noise``,
        ``reset_noise_scale``, ``rig``, ``signing_key_file``, ``start_from`` and the reward
        weights), documented there.
    **settings
        Any of those settings as keywords, over ``config`` (``gym.make(ID,
        params="quanser-heli", frame_skip=10)``); an unknown one raises ``TypeError``.
    render_mode
        ``None`` or ``"rgb_array"`` (needs an OpenGL context: ``MUJOCO_GL=egl`` or
        ``osmesa`` on a machine without a display).
    width, height
        Rendered image size, pixels.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        params: str | Path | HeliParams | None = None,
        *,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        **settings: Any,
    ) -> None:
        if params is not None:
            settings["params"] = params
        cfg = EnvConfig.of(config, **settings)
        self.task = Task.build(cfg)
        self.rig_uri = rig = cfg.rig
        self.is_sim = cfg.is_sim
        if not self.is_sim and (self.task.param_noise > 0 or self.task.reset_noise_scale > 0):
            raise ValueError(f"param_noise and reset_noise_scale randomise the twin; rig "
                             f"{rig!r} is not 'sim:' and cannot be randomised")
        self.signing_key_file = cfg.signing_key_file
        #: the take-off planner of each episode (``start_from``), else None
        self.takeoff = TakeOffPlanner() if cfg.takes_off else None
        self._takeoff_envelope = Envelope.for_params(self.params)
        #: the reference this episode follows: the take-off, then ``reference`` whole
        self.episode_reference: Any = self.reference
        #: this episode's take-off (:meth:`twin.run.takeoff.TakeOff.describe`), else None
        self.takeoff_doc: dict[str, Any] | None = None
        self._takeoff_steps = 0
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.width, self.height = int(width), int(height)
        self.action_space = self.task.action_space()
        self.observation_space = self.task.observation_space()

        # A HAL rig is built now (a bad URI fails here, at make()), opened at the first reset.
        self.rig: Rig | None = None if self.is_sim else self._hal_rig()
        self._rig_opened = False
        self.plant = self.params
        self._renderer: RigRenderer | None = None
        self._k = 0
        self._prev_action = np.zeros(2)
        self._sample = None
        self._obs = np.zeros(terms.OBS_SIZE)
        self._done = True

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: (re)build or re-arm the rig, read the first sample."""
        super().reset(seed=seed)
        rng, task = self.np_random, self.task
        x0 = np.zeros(4)
        if self.is_sim:
            plant = (self.params.perturbed(rng, task.param_noise) if task.param_noise > 0
                     else self.params)
            if task.reset_noise_scale > 0:
                s = task.reset_noise_scale
                x0 = rng.uniform(-s, s, size=4)
            self._close_rig()
            self.plant = plant
            self.rig = open_rig(SIM_URI, params=plant, backlash=self.backlash,
                                initial_state=x0)
            self.rig.open()
        elif self.rig is None:
            self.rig = self._hal_rig()
            self.rig.open()
        elif not self._rig_opened:
            self.rig.open()
        else:
            self.rig.disarm()   # a lockstep rig starts a new episode at the next arm
        self._rig_opened = True
        self.rig.arm()
        self._k = 0
        self._prev_action = np.zeros(2)
        self._done = False
        self._sample = self.rig.read()
        self._plan_takeoff(self._sample.state)
        self._obs = self._observe(self._sample.state, 0.0)
        info = self._info(stop_reason=None, x0=x0)
        info["takeoff_s"] = self._takeoff_steps * self.period
        return self._obs.copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for ``frame_skip`` rig periods; return the usual five values.

        Raises
        ------
        RuntimeError
            ``step`` before ``reset`` or after the episode ended.
        NonFiniteCommand
            The action holds NaN or Inf (the rig is disarmed).

        A failure of the twin's physics does not raise: the episode is truncated with
        ``info["unstable"]`` (see Episode End).
        """
        if self._done or self.rig is None:
            raise RuntimeError("step() before reset() or after the episode ended; "
                               "call reset()")
        a = np.clip(terms.action_array(action, (2,)), -1.0, 1.0)
        u = a * self.action_range
        rig = self.rig
        stop_reason = unstable = None
        breach = False
        try:
            for _ in range(self.frame_skip):
                rig.write(u)
                self._sample = rig.read()
                self._k += 1
        except EnvelopeBreach as exc:   # the safety layer disarmed the rig
            breach, stop_reason = True, f"safety envelope: {exc}"
            self._k += 1
        except SimulationUnstable as exc:   # the twin's physics failed: truncated (below)
            unstable = str(exc)
            stop_reason = f"simulation unstable: {unstable}"
            self._k += 1
        except BaseException:   # any error, Ctrl-C included: stop the rig safely, re-raise
            self._done = True
            self._safe_stop()
            raise
        t = self._k * self.period
        ended = breach or unstable is not None
        obs = self._observe(self._sample.state, t) if not ended else self._obs
        z1 = obs[10:12]
        rewards = terms.reward_terms(z1, self.k_a, a, self._prev_action, self.dt, self.weights)
        if unstable is not None:
            rewards = {k: np.zeros(()) for k in rewards}
        if not ended:
            # a rig that takes off from its stop starts on it: until the scenario begins,
            # the episode ends where the safety layer would stop the rig (2 deg wider)
            envelope = (self._takeoff_envelope if self._k <= self._takeoff_steps
                        else self.envelope)
            if terms.envelope_left(obs[0:4], envelope):
                breach, stop_reason = True, f"reached a pitch stop: {obs[0]:.4f} rad"
            elif terms.constraint_breached(z1, self.k_a):
                breach, stop_reason = True, (f"output constraint |z1| >= k_a: z1 = "
                                             f"{z1.tolist()} rad, k_a = {self.k_a.tolist()}")
        if breach:
            rewards["reward_survive"] = np.zeros(())
        truncated = not breach and (unstable is not None or self._k >= self.max_episode_steps
                                    * self.frame_skip + self._takeoff_steps)
        self._prev_action = a
        self._obs = obs
        if breach or truncated:
            self._done = True
            self._safe_stop()
        reward = float(sum(float(v) for v in rewards.values()))
        info = self._info(stop_reason=stop_reason)
        info.update({k: float(v) for k, v in rewards.items()})
        info["u_d"] = u
        if unstable is not None:
            log.warning("episode truncated: %s", stop_reason)
            info["unstable"] = unstable
        return obs.copy(), reward, bool(breach), bool(truncated), info

    def render(self) -> np.ndarray | None:
        """An RGB image (height, width, 3) of the rig at the last sample, or None."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is not None and self._renderer.params is not self.plant:
            self._renderer.close()           # a new plant per reset: its own geometry
            self._renderer = None
        if self._renderer is None:
            self._renderer = RigRenderer(self.plant, width=self.width, height=self.height)
        state = self._obs[0:4] if self._sample is None else (
            self._sample.true_state if self._sample.true_state is not None
            else self._sample.state)
        return self._renderer.render(state)

    def close(self) -> None:
        """Disarm and close the rig; release the renderer."""
        self._close_rig()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ internals
    @property
    def last_sample(self) -> StateSample | None:
        """The rig's sample behind the current observation (None before the first reset)."""
        return self._sample

    @property
    def time(self) -> float:
        """Episode time, s: the number of rig periods taken times the period."""
        return self._k * self.period

    def _plan_takeoff(self, state: np.ndarray) -> None:
        """This episode's reference: from the pose of the reset's sample, the take-off
        (:mod:`twin.run.takeoff`), then the scenario whole; the episode is longer by the
        transition, in whole environment steps. Raises ``TakeOffError`` (the rig disarmed)
        if no transition reaches the scenario's start within its bounds."""
        self.episode_reference, self._takeoff_steps = self.reference, 0
        self.takeoff_doc = None
        if self.takeoff is None:
            return
        try:
            plan = self.takeoff.plan(self.reference, state)
        except ValueError:
            self._done = True
            self._safe_stop()
            raise
        skip = self.frame_skip
        self._takeoff_steps = -(-plan.steps(self.period) // skip) * skip
        self.takeoff_doc = plan.describe()
        if self._takeoff_steps:
            self.episode_reference = plan

    @property
    def takeoff_steps(self) -> int:
        """Rig periods of this episode's take-off (0: none), a multiple of ``frame_skip``."""
        return self._takeoff_steps

    def _observe(self, measured: np.ndarray, t: float) -> np.ndarray:
        ref = self.episode_reference(t)
        return terms.clip_observation(terms.observe(measured, ref.y_d, ref.yd_dot,
                                                    ref.yd_ddot), *self.task.observation_bounds)

    def _info(self, *, stop_reason: str | None, x0: np.ndarray | None = None
              ) -> dict[str, Any]:
        s = self._sample
        info: dict[str, Any] = {
            "t": self.time,
            "rig_time": float(s.t),
            "seq": int(s.seq),
            "state_true": None if s.true_state is None else np.array(s.true_state),
            "tau": np.array(s.tau),
            "u_sent": np.array(self.rig.last_sent),
            "flags": dict(s.flags),
            "stop_reason": stop_reason,
        }
        if x0 is not None:
            info["initial_state"] = x0
            info["plant"] = self.plant.name
        return info

    def _safe_stop(self) -> None:
        try:
            if self.rig is not None:
                self.rig.disarm()
        except _STOP_ERRORS as exc:  # the link may be why the episode ended
            log.error("disarm at the end of an episode failed: %s", exc)

    def _hal_rig(self) -> Rig:
        return open_rig(self.rig_uri, params=self.params,
                        signing_key_file=self.signing_key_file)

    def _close_rig(self) -> None:
        if self.rig is not None:
            try:
                self.rig.close()
            except _STOP_ERRORS as exc:
                log.error("closing the rig failed: %s", exc)
            finally:
                self.rig = None
        self._rig_opened = False

