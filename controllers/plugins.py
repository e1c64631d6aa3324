"""Control laws from outside the project: import paths and installed entry points.

Wherever a command takes a controller (``simulate``, ``replay --controller``, ``sweep``,
``tune``, ``validate``, the Gymnasium policies), it takes one of three things:

* a built-in registry name (``annibocc``, ``pid``, ...);
* an import path ``package.module:Class``: any importable class;
* the name of an entry point in the group :data:`ENTRY_POINT_GROUP` (``heli2dof.controllers``)
  of an installed distribution, which points at such a class.

The class implements :class:`controllers.base.Controller` (``compute``, ``reset``,
``describe``, ``name``, ``dt``) and is built as ``Class(model, dt, **gains)``. Optional
class attributes fill the rest of its :class:`~controllers.registry.ControllerEntry`:

====================  ============================================================
``gains_class``       its :class:`~controllers.gains.Gains` dataclass: ``--gain`` / ``--gains``
                      and recorded gains are checked against it exactly as for a built-in law
                      (without one, the law takes no gains)
``label``             display name (default: ``name``)
``colour``            matplotlib colour (default ``tab:olive``)
``summary``           one line for help texts (default: the docstring's first line)
``gain_sets``         named keyword sets, ``{name: {key: value}}`` (default: its defaults)
``uses_rng``          the constructor takes ``rng=`` (a numpy ``Generator``)
``tracks``            ``False`` for an open-loop profile (a breach then does not judge the run)
``constraint_bound``  the name of the gain that is the law's output-error bound per axis, rad
                      (the run is judged against it, an env policy gets the env's), e.g. ``"k_a"``
``batch``             the law for N rigs, ``batch(model, dt, n_rigs, **gains)`` (default:
                      :class:`EachRig`, one instance per rig; ``sweep`` and ``tune`` use it)
``tune_space``        ``{gain: (low, high)}`` searched by ``tune`` in log space, every entry of a
                      per-axis gain (default: each positive float or pair gain within a decade
                      of its default)
====================  ============================================================

Every failure to resolve a name raises :class:`PluginError` (a ``ValueError``) in one line
that names the path and what is missing. A built law's ``compute``, ``reset`` and
``describe`` raise :class:`PluginLawError` (a :class:`~controllers.errors.ControllerError`)
for an exception of the law's own, naming the law, the method and the exception (its
traceback chained), and ``compute`` for a return that is not a ``ControlOutput``: a front
end stops the run safely on it as on any law's error, instead of calling it a bug of its
own. The law's own :class:`~controllers.errors.ControllerError` passes unchanged.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import inspect
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import Controller, ControlOutput, Reference
from controllers.errors import ConstraintBreach, ControllerError
from controllers.gains import GainError, Gains

if TYPE_CHECKING:
    from controllers.registry import ControllerEntry

__all__ = ["ENTRY_POINT_GROUP", "PluginError", "PluginLawError", "load_plugin", "plugin_path",
           "entry_point_names", "EachRig", "law_plugin_path", "tune_space", "check_instance",
           "DEFAULT_PLUGIN_COLOUR"]

#: The entry-point group an installed distribution registers its laws under.
ENTRY_POINT_GROUP = "heli2dof.controllers"
#: Figure colour of a plugin law that names none.
DEFAULT_PLUGIN_COLOUR = "tab:olive"
_METHODS = ("compute", "reset", "describe")
_CACHE: dict[str, ControllerEntry] = {}


class PluginError(ValueError):
    """A controller name that does not resolve to a usable law (one line: the path and what
    is missing)."""


def plugin_path(obj: Any) -> str:
    """``module:QualName`` of a controller class or instance (the import path a recording
    stores)."""
    cls = obj if inspect.isclass(obj) else type(obj)
    return f"{cls.__module__}:{cls.__qualname__}"


def law_plugin_path(controller: Any) -> str | None:
    """The import path a recording stores for ``controller``: ``module:Class`` of a plugin
    law (the single-rig class of an :class:`EachRig`), ``None`` for a built-in law."""
    from controllers.registry import REGISTRY

    if isinstance(controller, EachRig):
        controller = controller.laws[0]
    builtin = {e.cls for e in REGISTRY.values()} | {e.batch for e in REGISTRY.values()}
    if type(controller) in builtin:
        return None
    return plugin_path(controller)


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def entry_point_names() -> tuple[str, ...]:
    """Names of the installed laws in :data:`ENTRY_POINT_GROUP`."""
    return tuple(sorted(_entry_points()))


def _import(path: str) -> Any:
    """The object at ``package.module:Attr[.Attr]``."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise PluginError(f"{path}: not an import path (write package.module:Class)")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001  a user's module may raise anything on import;
        # it is reported as a PluginError that names the module and the error
        raise PluginError(f"{path}: module '{module_name}' does not import "
                          f"({type(exc).__name__}: {exc})") from None
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(f"{path}: module '{module_name}' has no '{attr}'") from None
    return obj


def _no_gains(path: str) -> type[Gains]:
    """An empty gains dataclass whose every key is refused with the reason."""

    @dataclasses.dataclass(frozen=True)
    class NoGains(Gains):
        @classmethod
        def from_mapping(cls, data: Mapping[str, Any], source: str,
                         base: Mapping[str, Any] | None = None,
                         law: str | None = None) -> NoGains:
            for key in {**(base or {}), **data}:
                raise GainError(f"{source}: {path} has no gain '{key}' (it declares no gains "
                                "dataclass, gains_class, so it takes no gains)")
            return cls()

    NoGains.__qualname__ = NoGains.__name__ = f"NoGains[{path}]"
    NoGains.declared = False
    return NoGains


def _check_class(path: str, cls: Any) -> type[Gains]:
    """The gains dataclass of a plugin class; PluginError if the class breaks the protocol."""
    if not inspect.isclass(cls):
        raise PluginError(f"{path}: is a {type(cls).__name__}, not a class implementing "
                          "controllers.Controller")
    missing = [m for m in _METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise PluginError(f"{path}: not a controllers.Controller: no method "
                          + ", ".join(missing))
    gains = getattr(cls, "gains_class", None)
    if gains is None:
        return _no_gains(path)
    if not (inspect.isclass(gains) and issubclass(gains, Gains)
            and dataclasses.is_dataclass(gains)):
        raise PluginError(f"{path}: gains_class {gains!r} is not a controllers.gains.Gains "
                          "dataclass")
    try:
        gains()
    except (TypeError, ValueError) as exc:
        raise PluginError(f"{path}: the defaults of gains_class {gains.__name__} do not "
                          f"fit: {exc}") from None
    return gains


class PluginLawError(ControllerError):
    """A plugin law's method raised an exception of its own (chained as ``__cause__``), or
    its ``compute`` returned something that is not a ``ControlOutput``."""


def _call(path: str, name: str, func: Callable[..., Any], law: Any, args: tuple,
          kwargs: dict[str, Any]) -> Any:
    """``func(law, *args, **kwargs)``, the law's method ``name``: its own exceptions become
    :class:`PluginLawError` naming ``path`` and the method; a ``compute`` that returns no
    ``ControlOutput`` too."""
    try:
        out = func(law, *args, **kwargs)
    except ControllerError:
        raise
    except Exception as exc:  # noqa: BLE001  the law's own bug: named as the law's
        at = (f" at t={args[0]:.6g} s" if name == "compute" and args
              and isinstance(args[0], int | float) else "")
        raise PluginLawError(f"{path}: {name}() raised {type(exc).__name__}: "
                             f"{exc}{at}") from exc
    if name == "compute" and not isinstance(out, ControlOutput):
        raise PluginLawError(f"{path}: compute() returned {type(out).__name__}, "
                             "not a controllers.base.ControlOutput")
    return out


class _Guarded:
    """A plugin law's method, as an attribute of the instance: the law's own exceptions
    become :class:`PluginLawError` naming ``path`` and the method (picklable: it holds the
    law and the method's name, not a closure)."""

    __slots__ = ("law", "name", "path")

    def __init__(self, path: str, law: Any, name: str) -> None:
        self.path, self.law, self.name = path, law, name

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return _call(self.path, self.name, getattr(type(self.law), self.name), self.law,
                     args, kwargs)


_GUARDED_CLASSES: dict[tuple[str, type], type] = {}


def _guarded_class(path: str, cls: type) -> type:
    """A subclass of ``cls`` (same name, module and slots layout: ``__slots__ = ()``) whose
    methods are :func:`_call` of ``cls``'s: the guard of a law whose instances take no
    attributes (``__slots__`` without ``__dict__``). Pickled as ``cls`` re-guarded."""
    key = (path, cls)
    if key in _GUARDED_CLASSES:
        return _GUARDED_CLASSES[key]

    def method(name: str) -> Callable[..., Any]:
        func = getattr(cls, name)

        def guarded(self: Any, *args: Any, **kwargs: Any) -> Any:
            return _call(path, name, func, self, args, kwargs)

        guarded.__name__ = guarded.__qualname__ = name
        guarded.__doc__ = func.__doc__
        return guarded

    def __reduce_ex__(self: Any, protocol: int) -> Any:  # noqa: N807 - pickle's protocol
        rv = object.__reduce_ex__(self, max(int(protocol), 2))
        if isinstance(rv, tuple) and rv and getattr(rv[0], "__name__", "") == "__newobj__":
            return (_new_guarded, (path, cls), *rv[2:])
        return rv

    namespace = {name: method(name) for name in _METHODS}
    namespace.update(__slots__=(), __reduce_ex__=__reduce_ex__, __module__=cls.__module__,
                     __qualname__=cls.__qualname__, __doc__=cls.__doc__)
    sub = type(cls.__name__, (cls,), namespace)
    _GUARDED_CLASSES[key] = sub
    return sub


def _new_guarded(path: str, cls: type) -> Any:
    """An empty instance of :func:`_guarded_class` (unpickling; its state follows)."""
    sub = _guarded_class(path, cls)
    return sub.__new__(sub)


def _guard(path: str, law: Any) -> Any:
    """``law`` with its methods :class:`_Guarded`: set on the instance (``object.__setattr__``,
    past a frozen dataclass' refusal), or, where the instance takes no attributes
    (``__slots__`` without ``__dict__``), by its class swapped for :func:`_guarded_class`.

    Raises
    ------
    PluginError
        Neither is possible (a class whose layout refuses the swap).
    """
    if hasattr(law, "__dict__"):
        for name in _METHODS:
            object.__setattr__(law, name, _Guarded(path, law, name))
        return law
    try:
        object.__setattr__(law, "__class__", _guarded_class(path, type(law)))
    except TypeError as exc:
        raise PluginError(f"{path}: its instances take no attributes (__slots__) and its "
                          f"class cannot be wrapped ({exc}); add '__dict__' to __slots__ or "
                          "drop __slots__") from None
    return law


def check_instance(path: str, controller: Any) -> Controller:
    """``controller`` if it has every member of the protocol, else PluginError."""
    if not isinstance(controller, Controller):
        need = ("name", "dt", *_METHODS)
        missing = [m for m in need if not hasattr(controller, m)]
        raise PluginError(f"{path}: its instance is not a controllers.Controller: no "
                          + ", ".join(missing or ["(protocol member)"]))
    return controller


def _gain_sets(path: str, cls: Any, gains: type[Gains]) -> Mapping[str, Mapping[str, Any]]:
    from controllers.registry import DEFAULT_GAIN_SET

    sets = getattr(cls, "gain_sets", None) or {DEFAULT_GAIN_SET: {}}
    if not isinstance(sets, Mapping) or not all(isinstance(v, Mapping) for v in sets.values()):
        raise PluginError(f"{path}: gain_sets must map a set name to {{gain: value}}")
    for name, values in sets.items():
        try:
            gains.from_mapping(values, source=f"gain set {name}", law=path)
        except GainError as exc:
            raise PluginError(f"{path}: {exc}") from None
    return MappingProxyType({k: MappingProxyType(dict(v)) for k, v in sets.items()})


def _build_checked(path: str, cls: Any, gains: type[Gains]) -> Any:
    def build(model: Any, dt: float, **kwargs: Any) -> Controller:
        law = check_instance(path, cls(model, dt, **kwargs))
        if gains.declared and not isinstance(getattr(law, "gains", None), gains):
            raise PluginError(f"{path}: declares gains_class {gains.__name__}, but its "
                              f"instance holds no {gains.__name__} as .gains")
        return _guard(path, law)

    build.__qualname__ = build.__name__ = cls.__name__
    build.__wrapped_class__ = cls  # type: ignore[attr-defined]
    return build


def load_plugin(spec: str) -> ControllerEntry:
    """The registry entry of a plugin law: an import path or an entry-point name.

    Raises
    ------
    PluginError
        Unknown name, a module that does not import, a class that breaks the protocol, a
        gains dataclass or gain set that does not fit.
    """
    cached = _CACHE.get(spec)
    if cached is not None:
        return cached
    from controllers.registry import CONTROLLER_NAMES, REGISTRY, ControllerEntry

    if ":" in spec:
        path, obj = spec, _import(spec)
    else:
        eps = _entry_points()
        ep = eps.get(spec)
        if ep is None:
            installed = (f"installed plugins: {', '.join(sorted(eps))}" if eps
                         else "no plugin is installed")
            raise PluginError(f"unknown controller {spec!r}; choose one of "
                              f"{', '.join(CONTROLLER_NAMES)} ({installed} under the entry "
                              f"point group {ENTRY_POINT_GROUP}), or an import path "
                              "package.module:Class")
        path = ep.value
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001  an installed plugin may raise anything on
            # load; it is reported as a PluginError that names the entry point and the error
            raise PluginError(f"{spec}: entry point {ENTRY_POINT_GROUP} -> {path} does not "
                              f"load ({type(exc).__name__}: {exc})") from None
        spec_note = f"{spec} ({path})"
        path = spec_note
    builtin = next((e for e in REGISTRY.values() if e.cls is obj), None)
    if builtin is not None:   # a built-in law by its import path: the law itself
        return builtin
    gains = _check_class(path, obj)
    doc = (inspect.getdoc(obj) or "").strip().splitlines()
    name = str(getattr(obj, "name", "") or obj.__name__)
    build = _build_checked(path, obj, gains)
    batch = getattr(obj, "batch", None)
    if batch is None:
        batch = _each_rig(build, gains)
    entry = ControllerEntry(
        name=spec, cls=build, label=str(getattr(obj, "label", name)),
        colour=str(getattr(obj, "colour", DEFAULT_PLUGIN_COLOUR)), gains=gains,
        summary=str(getattr(obj, "summary", "") or (doc[0] if doc else path)),
        gain_sets=_gain_sets(path, obj, gains), batch=batch,
        uses_rng=bool(getattr(obj, "uses_rng", False)),
        tracks=bool(getattr(obj, "tracks", True)), plugin=plugin_path(obj),
        constraint_bound=_constraint_bound(path, obj, gains))
    _CACHE[spec] = entry
    return entry


def _constraint_bound(path: str, cls: Any, gains: type[Gains]) -> str | None:
    """The declared ``constraint_bound`` of a plugin class; PluginError if it is no gain."""
    bound = getattr(cls, "constraint_bound", None)
    if bound is not None and bound not in gains.field_names():
        raise PluginError(f"{path}: constraint_bound {bound!r} is not one of its gains "
                          f"({', '.join(gains.field_names()) or 'none'})")
    return None if bound is None else str(bound)


def tune_space(entry: ControllerEntry) -> dict[str, tuple[float, float, int]]:
    """``{gain: (low, high, entries)}`` that ``tune`` searches for a plugin law.

    The class' ``tune_space`` (``{gain: (low, high)}``), else every float or pair gain whose
    default is positive, within a decade of it. ``entries`` is 2 for a per-axis gain.
    """
    fields = {f.name: f for f in dataclasses.fields(entry.gains)}
    declared = getattr(getattr(entry.cls, "__wrapped_class__", None), "tune_space", None)
    out: dict[str, tuple[float, float, int]] = {}
    defaults = entry.gains()
    for key, f in fields.items():
        kind = f.metadata.get("kind")
        if kind not in ("float", "pair"):
            continue
        n = 2 if kind == "pair" else 1
        if declared is not None:
            if key not in declared:
                continue
            low, high = (float(v) for v in declared[key])
        else:
            value = np.atleast_1d(np.asarray(getattr(defaults, key), dtype=float))
            if value.size == 0 or not np.all(value > 0) or not np.all(np.isfinite(value)):
                continue
            low, high = float(value.min()) / 10.0, float(value.max()) * 10.0
        out[key] = (low, high, n)
    return out


# ------------------------------------------------------------------ N rigs, one law each
def _each_rig(build: Callable[..., Controller], gains: type[Gains]) -> Any:
    def batch(model: Any, dt: float, n_rigs: int, **kwargs: Any) -> EachRig:
        laws = [build(model, dt, **kwargs) for _ in range(int(n_rigs))]
        return EachRig(laws, gains=laws[0].gains if laws and gains.declared else None)

    return batch


class EachRig:
    """A single-rig law over N rigs: one instance per rig, stepped in turn.

    The batched form of a plugin law that brings none of its own (``sweep``, ``tune``). A
    :class:`~controllers.errors.ConstraintBreach` of one instance is raised with its rig
    index, as the batched laws do.
    """

    def __init__(self, laws: list[Controller], gains: Gains | None = None) -> None:
        if not laws:
            raise ValueError("n_rigs must be >= 1, got 0")
        self.laws = laws
        self.n_rigs = len(laws)
        self.name = laws[0].name
        self.dt = laws[0].dt
        #: the laws' gains (their gains dataclass), None for a law that declares none
        self.gains = gains

    def reset(self) -> None:
        """Reset every rig's law."""
        for law in self.laws:
            law.reset()

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """``u_d`` (N, 2) of the rigs' states (N, 4) and a shared or per-rig reference."""
        x = np.asarray(measured_state, dtype=float)
        if x.shape != (self.n_rigs, 4):
            raise ValueError(f"measured_state must have shape ({self.n_rigs}, 4), got "
                             f"{x.shape}")
        parts = [np.asarray(a, dtype=float) for a in (reference.y_d, reference.yd_dot,
                                                      reference.yd_ddot)]
        u = np.empty((self.n_rigs, 2))
        for i, law in enumerate(self.laws):
            ref = Reference(*(p[i] if p.ndim == 2 else p for p in parts))
            try:
                u[i] = law.compute(t, x[i].copy(), ref).u_d
            except ConstraintBreach as exc:
                raise ConstraintBreach(exc.axis, exc.z1, exc.k_a, exc.t, rig=i) from None
        return ControlOutput(u, {})

    def describe(self) -> dict[str, Any]:
        """The first rig's law's description, and the number of rigs."""
        return {**self.laws[0].describe(), "n_rigs": self.n_rigs}
