"""A control law of :mod:`controllers` as a policy of the environment.

:class:`ControllerPolicy` turns an observation of :mod:`twin.envs.terms` back into what a
:class:`~controllers.base.Controller` takes (time, measured state, reference sample), calls
its public step, ``compute``, and returns the command divided by the environment's action
range. The law's model is the environment's ``nominal``, its period the environment step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers import Controller, Reference, controller_entry, make_controller

__all__ = ["ControllerPolicy"]


class ControllerPolicy:
    """``obs -> action`` through a controller's ``compute``.

    Parameters
    ----------
    controller
        Any :class:`~controllers.base.Controller` whose ``dt`` is the environment step.
    action_range
        Volts [Vp, Vy] of an action of +-1 (the environment's ``action_range``).

    Notes
    -----
    The policy keeps the episode clock itself (``t = k dt``); call :meth:`reset` with the
    environment's. Actions are clipped to [-1, 1], as the environment would.

    Examples
    --------
    >>> policy = ControllerPolicy.for_env(env, "annibocc")     # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)                          # doctest: +SKIP
    >>> policy.reset()                                         # doctest: +SKIP
    >>> obs, reward, terminated, truncated, info = env.step(policy(obs))  # doctest: +SKIP
    """

    def __init__(self, controller: Controller, action_range: np.ndarray) -> None:
        self.controller = controller
        self.action_range = np.asarray(action_range, dtype=float)
        self.dt = float(controller.dt)
        self.name = controller.name
        self._k = 0

    @classmethod
    def for_env(cls, env: Any, name: str, **gains: Any) -> ControllerPolicy:
        """The law ``name`` of :data:`controllers.CONTROLLER_NAMES` for ``env``.

        It is built on the environment's nominal model at its step ``env.dt``; ``gains`` are
        the law's constructor keywords; a law whose registry entry declares a constraint bound
        (``constraint_bound``: ANNIBOCC's ``k_a``) gets the environment's by default.
        """
        env = env.unwrapped   # a gymnasium Env (or wrapper): the environment itself
        entry = controller_entry(name)
        if entry.constraint_bound is not None:   # the law's barrier: the env's bound
            gains.setdefault(entry.constraint_bound, tuple(env.k_a.tolist()))
        controller = make_controller(name, env.nominal.model(), env.dt, **gains)
        return cls(controller, env.action_range)

    def reset(self) -> None:
        """Reset the law's internal state and the clock."""
        self.controller.reset()
        self._k = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The normalised action for observation ``obs``."""
        obs = np.asarray(obs, dtype=float)
        ref = Reference(obs[4:6].copy(), obs[6:8].copy(), obs[8:10].copy())
        out = self.controller.compute(self._k * self.dt, obs[0:4].copy(), ref)
        self._k += 1
        return np.clip(np.asarray(out.u_d, dtype=float) / self.action_range, -1.0, 1.0)
