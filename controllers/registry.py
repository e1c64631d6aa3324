"""Controller registry for the CLI: names and a factory.

The four laws: ANNIBOCC of Zhao et al. (2023), eqs. (16), (26), (27); the sliding-mode
baseline the paper compares against (Figs. 5-7); and the Quanser lab baselines LQR+I and PID.
"""

from __future__ import annotations

from typing import Any

from controllers.annibocc import ANNIBOCC
from controllers.base import Controller
from controllers.lqr import LQRController
from controllers.model import HeliModel
from controllers.pid import PIDController
from controllers.smc import SlidingModeController

__all__ = ["CONTROLLER_NAMES", "make_controller"]

_REGISTRY: dict[str, type] = {"annibocc": ANNIBOCC, "smc": SlidingModeController,
                              "lqr": LQRController, "pid": PIDController}
CONTROLLER_NAMES: tuple[str, ...] = ("annibocc", "smc", "lqr", "pid")
"""Valid controller names (CLI choices)."""


def make_controller(name: str, model: HeliModel, dt: float, **gains: Any) -> Controller:
    """Build a controller by name.

    Parameters
    ----------
    name
        One of :data:`CONTROLLER_NAMES`.
    model
        Nominal model.
    dt
        Control period, s.
    **gains
        Constructor keywords of that controller; an unknown keyword raises ``TypeError``.

    Raises
    ------
    ValueError
        Unknown controller name.
    """
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose one of "
                         f"{', '.join(CONTROLLER_NAMES)}") from None
    return cls(model, dt, **gains)
