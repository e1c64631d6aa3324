"""The registry of control laws: one entry per law, carrying everything the tools need.

The four laws: ANNIBOCC of Zhao et al. (2023), eqs. (16), (26), (27); the sliding-mode
baseline the paper compares against (Figs. 5-7); and the Quanser lab baselines LQR+I and PID.

An entry (:class:`ControllerEntry`) holds the class, a label and a colour for tables and
figures, the gains dataclass that checks every gain (constructor keywords, ``--gain``,
``--gains FILE.toml``, recorded settings), the named gain sets and which one a parameter
set gets by default, and how replay restores a recorded run's gains. Everything else
(:data:`CONTROLLER_NAMES`, the CLI choices, the figure colours) derives from
:data:`REGISTRY`, so that no code branches on a controller's name. Adding a law takes its
module, one entry in :data:`REGISTRY` and a test (see ``docs/extending.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from controllers.annibocc import ANNIBOCC
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.annibocc_law import GAIN_SETS as ANNIBOCC_GAIN_SETS
from controllers.annibocc_law import ANNIBOCCGains, default_gain_set
from controllers.base import Controller, as_pair
from controllers.excitation import ExcitationController, ExcitationGains
from controllers.gains import GainError, Gains
from controllers.lqr import PAPER_TUNED_GAINS as LQR_PAPER_TUNED
from controllers.lqr import LQRController, LQRGains
from controllers.lqr_batch import BatchLQR
from controllers.model import HeliModel
from controllers.pid import PAPER_TUNED_GAINS as PID_PAPER_TUNED
from controllers.pid import PIDController, PIDGains
from controllers.pid_batch import BatchPID
from controllers.smc import SlidingModeController, SMCGains
from controllers.smc_batch import BatchSMC

__all__ = ["ControllerEntry", "REGISTRY", "CONTROLLER_NAMES", "controller_entry",
           "make_controller", "DEFAULT_GAIN_SET", "recorded_law", "same_law", "law_entry",
           "constraint_bound"]

DEFAULT_GAIN_SET = "default"
"""Name of the only gain set of a law that has no named sets: its defaults."""


def restore_from_settings(entry: ControllerEntry, meta: Mapping[str, Any]) -> dict[str, Any]:
    """Constructor keywords of a recorded run, from its metadata (the default restore).

    Reads the ``gains`` the run recorded (:func:`twin.run.scenario.run_metadata`), or, in
    recordings made before those were stored, the keys of ``controller_settings`` (the
    law's ``describe()``) that are gains of ``entry``. Every value is checked by the law's
    gains dataclass.

    Raises
    ------
    GainError
        A recorded value that the gains dataclass rejects.
    """
    recorded = meta.get("gains")
    if not isinstance(recorded, Mapping):
        recorded = meta.get("controller_settings") or {}
    keys = entry.gains.field_names()
    data = {k: v for k, v in recorded.items() if k in keys}
    gains = entry.gains.from_mapping(data, source="recorded gains", law=entry.name)
    return gains.as_dict()


@dataclass(frozen=True)
class ControllerEntry:
    """One control law and its metadata.

    Attributes
    ----------
    name
        Registry name (CLI choice, recordings).
    cls
        The controller class: ``cls(model, dt, **gains)`` (plus ``rng=`` if ``uses_rng``).
    label
        Display name in tables and figure legends.
    colour
        Matplotlib colour of the law in figures.
    gains
        Its :class:`~controllers.gains.Gains` dataclass; its fields are the constructor's
        gain keywords.
    summary
        One line for help texts.
    gain_sets
        Named keyword sets; a law without named sets has one, :data:`DEFAULT_GAIN_SET`
        (its defaults).
    default_gain_set
        ``params name -> gain set`` used when none is asked for (e.g. the set tuned for a
        rig's preset).
    batch
        The law for N rigs at once, ``batch(model, dt, n_rigs, **gains)``, or ``None``.
    uses_rng
        The constructors take ``rng`` (a numpy ``Generator``).
    restore
        ``(entry, recording metadata) -> constructor keywords``: how replay rebuilds the
        recorded law; the default is :func:`restore_from_settings`.
    constraint_bound
        The name of the gain that is the law's output-error bound, per axis, rad (the
        barrier: the law raises :class:`~controllers.errors.ConstraintBreach` at it), or
        ``None`` for a law without one. Tools read the bound through :meth:`bound_of` and
        :func:`constraint_bound`, never by probing an instance.
    tracks
        The law tracks the reference, so a run is judged by it: a constraint breach makes
        the outcome ``breached`` (False for an open-loop profile, which tracks nothing).
    plugin
        ``module:Class`` of a law from outside the project (:mod:`controllers.plugins`;
        the import path a recording stores), ``None`` for a built-in law.
    """

    name: str
    cls: Callable[..., Controller]
    label: str
    colour: str
    gains: type[Gains]
    summary: str
    gain_sets: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: MappingProxyType({DEFAULT_GAIN_SET: {}}))
    default_gain_set: Callable[[str], str] = field(default=lambda params_name: DEFAULT_GAIN_SET)
    batch: Callable[..., Any] | None = None
    uses_rng: bool = False
    restore: Callable[[ControllerEntry, Mapping[str, Any]], dict[str, Any]] = field(
        default=restore_from_settings)
    tracks: bool = True
    plugin: str | None = None
    constraint_bound: str | None = None

    def __post_init__(self) -> None:
        bound = self.constraint_bound
        if bound is not None and bound not in self.gains.field_names():
            raise ValueError(f"controller {self.name}: constraint_bound {bound!r} is not one "
                             f"of its gains ({', '.join(self.gains.field_names())})")

    def gains_of(self, controller: Any) -> Gains | None:
        """The gains a built law of this entry holds (its ``gains``, an instance of
        :attr:`gains`: every built-in law, and a plugin law that declares a ``gains_class``,
        which its build checks), or ``None`` for a plugin law that declares none."""
        return controller.gains if self.gains.declared else None

    def bound_of(self, gains: Gains | Mapping[str, Any] | None) -> np.ndarray | None:
        """The law's output-error bound [pitch, yaw] (rad) in ``gains`` (a :class:`Gains`
        instance or a mapping of gain keywords), or ``None``: the law declares no bound,
        or the mapping does not hold it."""
        key = self.constraint_bound
        if key is None or gains is None:
            return None
        value = gains.get(key) if isinstance(gains, Mapping) else getattr(gains, key)
        return None if value is None else as_pair(value, key)

    def gain_set(self, name: str | None, params_name: str) -> tuple[str, dict[str, Any]]:
        """``(name, keywords)`` of gain set ``name`` (``None``: the default for the params).

        Raises
        ------
        GainError
            No such gain set for this law.
        """
        chosen = self.default_gain_set(params_name) if name is None else name
        if chosen not in self.gain_sets:
            raise GainError(f"--gain-set {chosen}: {self.name} has the gain sets "
                            f"{', '.join(self.gain_sets)}")
        return chosen, dict(self.gain_sets[chosen])

    def build(self, model: HeliModel, dt: float, *, rng: np.random.Generator | None = None,
              **gains: Any) -> Controller:
        """An instance on the nominal ``model`` at period ``dt`` (s); ``rng`` if it takes one."""
        extra = {"rng": rng} if self.uses_rng else {}
        return self.cls(model, dt, **gains, **extra)

    def build_batch(self, model: HeliModel, dt: float, n_rigs: int, *,
                    rng: np.random.Generator | None = None, **gains: Any) -> Any:
        """The law for ``n_rigs`` rigs (same gains and ``rng`` rule as :meth:`build`).

        Raises
        ------
        ValueError
            The law has no batched form.
        """
        if self.batch is None:
            raise ValueError(f"controller {self.name} has no batched form")
        extra = {"rng": rng} if self.uses_rng else {}
        return self.batch(model, dt, n_rigs, **gains, **extra)


REGISTRY: Mapping[str, ControllerEntry] = MappingProxyType({e.name: e for e in (
    ControllerEntry(
        name="annibocc", cls=ANNIBOCC, label="ANNIBOCC", colour="tab:blue",
        gains=ANNIBOCCGains, batch=BatchANNIBOCC, uses_rng=True,
        summary="adaptive NN control with backlash and output constraints (the paper's)",
        gain_sets=MappingProxyType(ANNIBOCC_GAIN_SETS), default_gain_set=default_gain_set,
        constraint_bound="k_a"),
    ControllerEntry(
        name="smc", cls=SlidingModeController, label="SMC", colour="tab:red",
        gains=SMCGains, batch=BatchSMC, summary="sliding-mode baseline of the paper"),
    ControllerEntry(
        name="lqr", cls=LQRController, label="LQR+I", colour="tab:green",
        gains=LQRGains, batch=BatchLQR, summary="LQR with integral action (Quanser lab baseline)",
        gain_sets=MappingProxyType({DEFAULT_GAIN_SET: {}, "paper-tuned": LQR_PAPER_TUNED})),
    ControllerEntry(
        name="pid", cls=PIDController, label="PID", colour="tab:purple",
        gains=PIDGains, batch=BatchPID, summary="per-axis PID with gravity feed-forward",
        gain_sets=MappingProxyType({DEFAULT_GAIN_SET: {}, "paper-tuned": PID_PAPER_TUNED})),
    ControllerEntry(
        name="excitation", cls=ExcitationController, label="excitation", colour="tab:gray",
        gains=ExcitationGains, summary="open-loop voltage profile for identification "
                                       "(steps, chirp, prbs; not a feedback law)",
        tracks=False),
)})
"""Every control law, by registry name."""

CONTROLLER_NAMES: tuple[str, ...] = tuple(REGISTRY)
"""Valid controller names (CLI choices)."""


def controller_entry(name: str) -> ControllerEntry:
    """The registry entry of ``name``: a built-in law, an import path
    ``package.module:Class`` or an installed entry point (:mod:`controllers.plugins`).

    Raises
    ------
    ValueError
        Unknown controller name, or a plugin that does not resolve
        (:class:`~controllers.plugins.PluginError`, naming the path and what is missing).
    """
    entry = REGISTRY.get(name)
    if entry is not None:
        return entry
    from controllers.plugins import load_plugin

    return load_plugin(str(name))


def law_entry(controller: Any) -> ControllerEntry:
    """The registry entry of a built controller (single-rig or batched): a built-in law by
    its class, a plugin law by its import path (:func:`controllers.plugins.load_plugin`).

    Raises
    ------
    ValueError
        A plugin law whose class does not resolve by its import path.
    """
    from controllers.plugins import law_plugin_path, load_plugin

    path = law_plugin_path(controller)
    if path is None:
        kind = type(controller)
        return next(e for e in REGISTRY.values() if kind in (e.cls, e.batch))
    return load_plugin(path)


def constraint_bound(controller: Any) -> np.ndarray | None:
    """The output-error bound [pitch, yaw] (rad) a built controller declares through its
    registry entry (:attr:`ControllerEntry.constraint_bound`), with the value of its gains;
    ``None`` for a law without one."""
    entry = law_entry(controller)
    return entry.bound_of(entry.gains_of(controller))


def recorded_law(meta: Mapping[str, Any]) -> str | None:
    """The controller name that rebuilds a recorded run's law: its plugin import path
    (``controller_plugin``) if it was one, else its registry name; ``None`` if unrecorded."""
    path = meta.get("controller_plugin")
    if path:
        return str(path)
    name = meta.get("controller")
    return None if name is None else str(name)


def same_law(entry: ControllerEntry, meta: Mapping[str, Any]) -> bool:
    """Whether ``entry`` is the law a recording with metadata ``meta`` ran."""
    path = meta.get("controller_plugin")
    if entry.plugin is not None or path:
        return entry.plugin == path
    return meta.get("controller") == entry.name


def make_controller(name: str, model: HeliModel, dt: float, *,
                    rng: np.random.Generator | None = None, **gains: Any) -> Controller:
    """Build a controller by name.

    Parameters
    ----------
    name
        One of :data:`CONTROLLER_NAMES`, an import path ``package.module:Class`` or an
        installed entry point's name (:mod:`controllers.plugins`).
    model
        Nominal model.
    dt
        Control period, s.
    rng
        Generator for a law that draws random numbers (ignored by the others).
    **gains
        Gain keywords of that law (the fields of its gains dataclass); an unknown keyword
        raises ``TypeError``.

    Raises
    ------
    ValueError
        Unknown controller name.
    """
    return controller_entry(name).build(model, dt, rng=rng, **gains)
