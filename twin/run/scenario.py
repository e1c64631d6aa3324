"""The paper's scenario and the metadata every run records.

Zhao et al. (2023) section 4.1: x(0) = 0, y_d = [10 pi sin t / 180, 20 pi sin t / 180],
ANNIBOCC on the ``paper`` preset with backlash, 1 kHz; the figures span 25 s.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import numpy as np

import twin
from controllers import DEFAULT_K_A, Controller, ReferenceGenerator
from controllers.base import json_ready
from controllers.plugins import PluginError
from controllers.registry import ControllerEntry, law_entry
from twin.plant.params import HeliParams

__all__ = ["PAPER_DURATION_S", "run_metadata", "git_commit", "scenario_k_a"]

#: Length of the paper's simulation figures (Figs. 3-7), s.
PAPER_DURATION_S = 25.0


def git_commit() -> str | None:
    """The source tree's git commit, or None outside a checkout."""
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def scenario_k_a(controller: Controller) -> np.ndarray:
    """The output-error bound [pitch, yaw] (rad) that a run is judged against.

    The law's own bound where its registry entry declares one
    (:attr:`~controllers.registry.ControllerEntry.constraint_bound`: ANNIBOCC's ``k_a``);
    for every other law, the ANNIBOCC default, so that every controller is held to the same
    bound.
    """
    entry = _entry(controller)
    k_a = None if entry is None else entry.bound_of(entry.gains_of(controller))
    return np.asarray(DEFAULT_K_A if k_a is None else k_a, dtype=float)


def _entry(controller: Controller) -> ControllerEntry | None:
    """The registry entry of a built controller (:func:`controllers.registry.law_entry`), or
    None for one that is no law of the registry (a test's stand-in): it declares nothing."""
    try:
        return law_entry(controller)
    except PluginError:
        return None


def run_metadata(
    *,
    controller: Controller,
    plant: HeliParams,
    nominal: HeliParams,
    reference: ReferenceGenerator,
    duration: float,
    rig_uri: str,
    backlash: bool,
    seed: int | None,
    gain_set: str | None = None,
    gain_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Static description of a run (stored in recordings and summaries).

    ``gains`` is the law's full gains dataclass (what replay restores, through the
    controller registry), ``controller_plugin`` the import path ``module:Class`` of a law
    from outside the project (``None`` for a built-in one), ``gain_set`` the named set they
    started from and ``gain_overrides`` the gains given over it (``--gains``, ``--gain``).
    """
    from controllers.plugins import law_plugin_path

    entry = _entry(controller)
    gains = None if entry is None else entry.gains_of(controller)
    return json_ready({
        "package": "heli2dof",
        "version": twin.__version__,
        "git_commit": git_commit(),
        "controller": controller.name,
        "controller_plugin": law_plugin_path(controller),
        "controller_settings": controller.describe(),
        "gain_set": gain_set,
        "gain_overrides": dict(gain_overrides or {}),
        "gains": None if gains is None else gains.as_dict(),
        "plant": plant.to_dict(),
        "nominal": nominal.to_dict(),
        "reference": reference.describe(),
        "duration_s": duration,
        "control_period_s": plant.control_period,
        "rig": rig_uri,
        "backlash": backlash,
        "seed": seed,
        "k_a": scenario_k_a(controller),
    })
