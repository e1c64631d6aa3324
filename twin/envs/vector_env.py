"""The vector form of ``heli2dof/Heli2DOF-v0``: N twins stepped by the batch engine.

``gymnasium.make_vec("heli2dof/Heli2DOF-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` builds :class:`Heli2DOFVectorEnv`: one
:class:`~twin.plant.batch.BatchTwin` of N rigs, stepped together in MuJoCo's thread pool,
not N processes. Observation, action, reward and episode end are the functions of
:mod:`twin.envs.terms`, the same as the single environment's, so with the same seeds and
actions the vector form gives the same transitions as N single environments (tested, bit
for bit: ``mujoco.batch`` equals a loop of single ``MjData``), with these differences:

- it simulates the twin only (``rig="sim:"``), and its rigs keep the parameters they were
  built with, so ``param_noise`` must be 0 (initial-state noise is drawn per rig and reset);
- there is no :class:`~twin.hal.safety.SafeRig` in the loop (no rig to protect): the
  action is within the voltage limits by construction, and the episode ends at the pitch
  stops as in the single environment (whose safety layer, 2 deg wider, never acts first
  after a take-off; during one, the episode ends at the safety layer's envelope, at the
  end of the step where the single environment's safety layer stops it within the step).

Take-off from rest (``start_from="rest"``) is the single environment's: each rig's episode
follows its own transition of :mod:`twin.run.takeoff` from the pose it reports at reset
(``info["takeoff_s"]`` at reset, ``takeoff_steps``), then the reference whole.

Autoreset is Gymnasium's default, ``NEXT_STEP``: the step after an episode ended resets
that rig (reward 0, not terminated) and returns its first observation.

**A rig whose physics fails** (a MuJoCo warning such as ``BADQVEL``, or a non-finite state:
:class:`~twin.plant.batch.BatchUnstable`) ends its episode **truncated**, as the single
environment's does: the failure lies outside the task's MDP (Gymnasium's ``truncated``: an
episode ended before a terminal state is reached). That step reports the rig's last valid
observation, reward 0 (every term) and ``info["unstable"]``, an object array with the
failure's message where a rig failed and None elsewhere, with its mask
``info["_unstable"]`` (the keys are present only at a step where some rig failed, as a
``SyncVectorEnv`` of single environments gives them). The next step autoresets the rig from
its own generator, as any ended episode; the other rigs step on undisturbed, bit for bit as
in a run without the failure (``tests/test_envs_unstable.py``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from twin.envs import terms
from twin.envs.task import SIM_URI, EnvConfig, Task, TaskView
from twin.hal.safety import Envelope
from twin.plant.batch import BatchTwin, BatchUnstable
from twin.plant.params import HeliParams
from twin.run.takeoff import TakeOffPlanner, quintic_values

__all__ = ["Heli2DOFVectorEnv"]

log = logging.getLogger(__name__)


class Heli2DOFVectorEnv(TaskView, VectorEnv):
    """N twins of :class:`~twin.envs.heli_env.Heli2DOFEnv` in one batch.

    Parameters
    ----------
    num_envs
        Number of rigs N.
    config, **settings
        The settings shared with :class:`~twin.envs.heli_env.Heli2DOFEnv`: an
        :class:`~twin.envs.task.EnvConfig` and/or its fields as keywords (``rig`` must be
        ``sim:``, ``param_noise`` 0, and there is no ``signing_key_file``).
    nthread
        Threads of the batch engine (default: the number of CPUs).
    render_mode
        Must be None (render one rig with the single environment).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        params: str | Path | HeliParams | None = None,
        *,
        config: EnvConfig | None = None,
        nthread: int | None = None,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        if params is not None:
            settings["params"] = params
        cfg = EnvConfig.of(config, **settings)
        rig, param_noise = cfg.rig, cfg.param_noise
        if not (isinstance(rig, str) and rig.startswith(SIM_URI)):
            raise ValueError(f"the vector form simulates the twin only (rig='sim:'), got "
                             f"rig={rig!r}; use the single environment for a MAVLink rig")
        if float(param_noise) != 0.0:
            raise ValueError("the vector form's rigs keep the parameters they are built with "
                             f"(BatchTwin), so param_noise must be 0, got {param_noise!r}")
        if cfg.signing_key_file is not None:
            raise ValueError("the vector form simulates the twin: no signing_key_file")
        if render_mode is not None:
            raise ValueError(f"the vector form does not render (render_mode={render_mode!r});"
                             " render one rig with the single environment")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.task = Task.build(cfg)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.batch = BatchTwin(self.params, self.num_envs, backlash=self.backlash,
                               nthread=nthread)
        self.reset_noise_scale = self.task.reset_noise_scale
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.single_action_space = self.task.action_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = self.task.observation_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        n = self.num_envs
        self._rngs = [seeding.np_random()[0] for _ in range(n)]
        self._k = np.zeros(n, dtype=np.int64)
        self._prev_action = np.zeros((n, 2))
        self._prev_done = np.zeros(n, dtype=bool)
        #: rigs whose episode ended on a physics failure, still latched in the batch
        self._failed = np.zeros(n, dtype=bool)
        self._obs = np.zeros((n, terms.OBS_SIZE))
        #: the take-off planner (``start_from``), else None; each rig's transition: its
        #: duration (s, 0: none), quintic coefficients (6, N, 2) and rig periods
        self.takeoff = TakeOffPlanner() if cfg.takes_off else None
        self._takeoff_envelope = Envelope.for_params(self.params)
        self._takeoff_s = np.zeros(n)
        self._takeoff_coef = np.zeros((6, n, 2))
        self._takeoff_steps = np.zeros(n, dtype=np.int64)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every rig (rig ``i`` seeded with ``seed + i``, as ``SyncVectorEnv`` does).

        ``options={"reset_mask": mask}`` resets only the rigs where ``mask`` is true.
        """
        n = self.num_envs
        if seed is not None:
            seeds = ([seed + i for i in range(n)] if isinstance(seed, int | np.integer)
                     else list(seed))
            if len(seeds) != n:
                raise ValueError(f"expected {n} seeds, got {len(seeds)}")
            for i, s in enumerate(seeds):
                if s is not None:
                    self._rngs[i] = seeding.np_random(int(s))[0]
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool).reshape(n)
        self._reset_rigs(np.flatnonzero(mask), full=bool(mask.all()))
        self._prev_done[mask] = False
        self._failed[mask] = False
        return self._obs.copy(), {"t": self._k * self.period,
                                  "takeoff_s": self._takeoff_steps * self.period}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """Hold ``actions`` (N, 2) for ``frame_skip`` periods on every rig; autoreset the
        rigs whose episode ended at the previous step.

        A rig whose physics fails ends its episode truncated, with ``info["unstable"]`` (see
        the module's docstring); the other rigs step on."""
        a = np.clip(terms.action_array(actions, (self.num_envs, 2)), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError("non-finite action; nothing was stepped")
        resetting = self._prev_done.copy()
        a[resetting] = 0.0
        u = a * self.action_range
        if self._failed.any():   # lift their latch; they are reset from their generators below
            self.batch.reset(ids=np.flatnonzero(self._failed))
            self._failed[:] = False
        failures = self._advance(u)
        self._k[~resetting] += self.frame_skip
        t = self._k * self.period
        obs = self._observe(np.arange(self.num_envs), t)
        failed = None
        if failures:   # a rig reset at this step is set anew anyway
            failed = np.zeros(self.num_envs, dtype=bool)
            failed[list(failures)] = True
            failed &= ~resetting
            obs[failed] = self._obs[failed]     # its last valid observation
            if not failed.any():
                failed = None
        z1 = obs[:, 10:12]
        rewards = terms.reward_terms(z1, self.k_a, a, self._prev_action, self.dt,
                                     self.weights)
        # a rig taking off may start on its stop: until its scenario begins, its episode
        # ends at the safety layer's envelope (2 deg wider), as the single environment's
        left = np.where(self._k <= self._takeoff_steps,
                        terms.envelope_left(obs[:, 0:4], self._takeoff_envelope),
                        terms.envelope_left(obs[:, 0:4], self.envelope))
        terminated = left | terms.constraint_breached(z1, self.k_a)
        rewards["reward_survive"][terminated] = 0.0
        truncated = ~terminated & (self._k >= self.max_episode_steps * self.frame_skip
                                   + self._takeoff_steps)
        if failed is not None:
            terminated[failed], truncated[failed] = False, True
            for v in rewards.values():
                v[failed] = 0.0
        reward = sum(rewards.values())
        self._obs = obs
        self._prev_action = a
        if resetting.any():
            self._reset_rigs(np.flatnonzero(resetting), full=False)
            reward[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
            for v in rewards.values():
                v[resetting] = 0.0
        self._prev_done = terminated | truncated
        info: dict[str, Any] = {"t": self._k * self.period, **rewards}
        if failed is not None:
            self._failed = failed
            why = np.full(self.num_envs, None, dtype=object)
            for r in np.flatnonzero(failed):
                why[r] = failures[int(r)]
            info["unstable"], info["_unstable"] = why, failed.copy()
        return self._obs.copy(), reward, terminated, truncated, info

    @property
    def takeoff_steps(self) -> np.ndarray:
        """Rig periods of each rig's take-off this episode (0: none), multiples of
        ``frame_skip``."""
        return self._takeoff_steps.copy()

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the batch engine's thread pool."""
        self.batch.close()

    # ------------------------------------------------------------------ internals
    def _advance(self, u: np.ndarray) -> dict[int, str]:
        """``frame_skip`` periods of every rig at ``u`` (V); the rigs whose physics failed,
        each with its first failure's message. A failed rig is latched in the batch and not
        stepped again until reset; the others advance as without it."""
        failures: dict[int, str] = {}
        for _ in range(self.frame_skip):
            try:
                self.batch.step(u)
            except BatchUnstable as exc:
                for r, why in zip(exc.rigs.tolist(), exc.reasons, strict=True):
                    if r not in failures:
                        failures[r] = why
                        log.warning("rig %d of the vector env unstable (its episode is "
                                    "truncated): %s", r, why)
        return failures

    def _reset_rigs(self, ids: np.ndarray, *, full: bool) -> None:
        """Initial states of rigs ``ids`` from their own generators, as the single env does."""
        x0 = np.zeros((len(ids), 4))
        s = self.reset_noise_scale
        if s > 0:
            for j, i in enumerate(ids):
                x0[j] = self._rngs[i].uniform(-s, s, size=4)
        self.batch.reset(x0, ids=None if full else ids)
        self._k[ids] = 0
        self._prev_action[ids] = 0.0
        self._plan_takeoffs(ids)
        self._obs[ids] = self._observe(ids, np.zeros(len(ids)))

    def _plan_takeoffs(self, ids: np.ndarray) -> None:
        """Each rig's transition from the pose it reports (as the single environment's
        ``_plan_takeoff``); raises ``TakeOffError`` if none keeps its bounds."""
        self._takeoff_s[ids] = 0.0
        self._takeoff_steps[ids] = 0
        if self.takeoff is None:
            return
        measured = self.batch.measured
        skip = self.frame_skip
        for i in ids:
            plan = self.takeoff.plan(self.reference, measured[i])
            self._takeoff_s[i] = plan.duration
            self._takeoff_coef[:, i] = plan.coefficients
            self._takeoff_steps[i] = -(-plan.steps(self.period) // skip) * skip

    def _observe(self, ids: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Observations of rigs ``ids`` at their episode times ``t`` (s): the reference each
        follows, its take-off (a quintic up to its duration) then the scenario delayed by
        it."""
        after = t - self._takeoff_s[ids]
        y_d, yd_dot, yd_ddot = self.reference.evaluate(np.maximum(after, 0.0))
        inside = after < 0.0
        if inside.any():
            rigs = ids[inside]
            p, v, acc = quintic_values(self._takeoff_coef[:, rigs], t[inside][:, None])
            y_d, yd_dot, yd_ddot = (np.array(x, dtype=float) for x in (y_d, yd_dot, yd_ddot))
            y_d[inside], yd_dot[inside], yd_ddot[inside] = p, v, acc
        return terms.clip_observation(
            terms.observe(self.batch.measured[ids], y_d, yd_dot, yd_ddot),
            *self.task.observation_bounds)
