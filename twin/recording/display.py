"""How a person reads a run: the display unit, the viewer's display series, the summary table.

The recording and its export stay SI (radians). Angles are *shown* in one display unit,
:data:`ANGLE_UNIT` (degrees, what the CLI summary prints), everywhere a person reads them:
the summary table, the results panel and the viewer's plots. rerun 0.41 has no scale on a
plotted series (a visualizer's component mapping selects fields with a jq-like selector,
with no arithmetic; a blueprint's axis has a range, not a unit), so for the plots the
recorder writes **display series**: the angles in degrees, made per chunk from the SI
values (:func:`fill_display`), in the entities of
:data:`~twin.recording.schema.DISPLAY_HOSTS` (``/display``, every tenth step and the
last one: layout ``/4``; a host not listed there carries them after its SI series, every
step, as in ``/3``). They are signals of no ``/meta/layout`` (its ``display_json`` names
them), so that export, ``replay --resim`` and ``--controller`` see exactly the SI signals.
A view shows the series it plots and hides
the others with a ``visible_series`` override (:func:`internal_masks` for the controller
internals, plotted from the SI entities themselves):

====================  =====================================================  ==========
SI entity             display series (in ``/display``)                       unit
====================  =====================================================  ==========
``/tracking/<ax>``    ``measured_deg``, ``y_d_deg``, ``upper_deg``,          deg
                      ``lower_deg``
``/rate/<ax>``        ``true_deg``, ``measured_deg``, ``y_d_deg``            deg/s
``/error/<ax>``       ``z1_deg``; ``z1_ka`` (z1 / k_a), ``ka_upper`` (+1),   deg; 1
                      ``ka_lower`` (-1)
====================  =====================================================  ==========
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.recording.schema import (
    AXES,
    CONTROLLER,
    DISPLAY_HOSTS,
    HOSTED,
    Layout,
    column_name,
    stored_layout,
)
from twin.text import counted

__all__ = ["ANGLE_UNIT", "DEG_PER_RAD", "DEG_SUFFIX", "Family", "FAMILIES", "family_of",
           "display_recipe", "display_keys", "with_display", "fill_display", "recipe_widths",
           "summary_rows", "summary_markdown", "Recipe", "internal_masks", "OTHER", "logged_layout",
           "logged_display"]

#: The unit angles are shown in (summary, results panel, plots), and its factor from rad.
ANGLE_UNIT = "deg"
DEG_PER_RAD = 180.0 / math.pi


@dataclass(frozen=True)
class Family:
    """A group of like-scaled controller diagnostics, shown in one panel.

    Attributes
    ----------
    key
        Entity leaf (``/display/internals/<key>``) and tab name.
    title
        Panel title, with the unit.
    names
        Diagnostic names that belong to it.
    """

    key: str
    title: str
    names: tuple[str, ...]


#: Controller diagnostics by family, in tab order. ``z1`` and ``e`` (the tracking error)
#: are left out: the error panels show them in the display unit.
FAMILIES = (
    Family("errors", "errors, α [rad/s]", ("z2", "alpha", "e_dot", "s")),
    Family("barrier", "barrier [1]", ("z1_over_ka", "V")),
    Family("adaptive", "adaptive [1]", ("w_norm", "V_w")),
    Family("network", "NN, α̇ [rad/s²]", ("nn_output", "alpha_dot")),
    Family("terms", "terms [V]", ("v", "tau_cmd", "tau", "ff", "p", "i", "d")),
)
_SKIPPED = ("z1", "e")
#: The family of diagnostics in none of :data:`FAMILIES`.
OTHER = Family("other", "other [SI]", ())


def family_of(name: str) -> Family | None:
    """The family of diagnostic ``name`` (None: not shown among the internals)."""
    if name in _SKIPPED:
        return None
    for family in FAMILIES:
        if name in family.names:
            return family
    return OTHER


#: SI entity -> its display series, appended after its SI series: per series (the SI column
#: it scales, or None for a constant; the factor, or the constant), and its key.
Recipe = dict[str, tuple[tuple[int | None, float, str], ...]]
#: Suffix of a display series' key: ``measured_deg`` is ``measured`` in degrees.
DEG_SUFFIX = "_deg"


def display_recipe(layout: Layout, k_a: Sequence[float]) -> Recipe:
    """The display series of the SI entities of ``layout``: the angles in degrees, in the
    row of the SI entity they come from (no entity of their own: a recording's cost goes by
    entity row, a series adds only its values).

    ``/tracking/<ax>``: ``<key>_deg`` of each SI series but ``true`` (the measurement is
    what the plot shows); ``/rate/<ax>``: ``<key>_deg`` of each; ``/error/<ax>``: ``z1_deg``,
    and where ``k_a`` is finite ``z1_ka`` (z1 / k_a) with the constants ``ka_upper`` (+1)
    and ``ka_lower`` (-1).

    Parameters
    ----------
    layout
        The SI layout (:func:`~twin.recording.recorder.entity_layout`).
    k_a
        Output-error bound [pitch, yaw], rad.
    """
    k_a = np.asarray(k_a, dtype=float)
    out: Recipe = {}
    for i, ax in enumerate(AXES):
        keys = layout.get(f"/tracking/{ax}", ())
        if keys:
            out[f"/tracking/{ax}"] = tuple((j, DEG_PER_RAD, key + DEG_SUFFIX)
                                           for j, key in enumerate(keys) if key != "true")
        keys = layout.get(f"/rate/{ax}", ())
        if keys:
            out[f"/rate/{ax}"] = tuple((j, DEG_PER_RAD, key + DEG_SUFFIX)
                                       for j, key in enumerate(keys))
        keys = layout.get(f"/error/{ax}", ())
        if "z1" in keys:
            z1 = keys.index("z1")
            series = [(z1, DEG_PER_RAD, "z1" + DEG_SUFFIX)]
            if np.isfinite(k_a[i]) and k_a[i] > 0:
                series += [(z1, 1.0 / float(k_a[i]), "z1_ka"), (None, 1.0, "ka_upper"),
                           (None, -1.0, "ka_lower")]
            out[f"/error/{ax}"] = tuple(series)
    return out


def display_keys(recipe: Recipe) -> Layout:
    """The display series' keys per SI entity (they follow its SI keys in every row)."""
    return {entity: tuple(key for _, _, key in series) for entity, series in recipe.items()}


def with_display(layout: Layout, recipe: Recipe) -> Layout:
    """Every entity's keys as logged: its SI keys, then its display keys."""
    extra = display_keys(recipe)
    return {entity: (*keys, *extra.get(entity, ())) for entity, keys in layout.items()}


def logged_layout(layout: Layout, recipe: Recipe, stored: Layout | None = None) -> Layout:
    """Every file entity's series as its rows hold them, for the SI ``layout``: its stored
    SI series (``stored``, default :func:`~twin.recording.schema.stored_layout`; a writer
    passes its append-only one, :func:`~twin.recording.schema.grown_layout`), then the
    display series (a hosted entity's as full names, ``/tracking/pitch:measured_deg``); a
    host's display series in the entity of :data:`~twin.recording.schema.DISPLAY_HOSTS`
    (``/4``: rows of their own, at a lower rate), after the file's stored entities."""
    stored = stored_layout(layout) if stored is None else stored
    out = {entity: list(keys) for entity, keys in stored.items()}
    for entity, keys in display_keys(recipe).items():
        host = HOSTED.get(entity)
        if host is None:
            out.setdefault(entity, []).extend(keys)
        else:
            out.setdefault(DISPLAY_HOSTS.get(host, host), []).extend(
                column_name(entity, k) for k in keys)
    return {entity: tuple(keys) for entity, keys in out.items()}


def logged_display(layout: Layout, recipe: Recipe) -> Layout:
    """The display series each file entity's rows hold after its stored ones (the file's
    ``display_json``)."""
    stored = stored_layout(layout)
    return {entity: keys[len(stored.get(entity, ())):]
            for entity, keys in logged_layout(layout, recipe).items()
            if len(keys) > len(stored.get(entity, ()))}


def internal_masks(layout: Layout) -> dict[str, dict[str, tuple[bool, ...]]]:
    """The controller internals by family, plotted from the SI entities: family key ->
    SI entity (``/controller``, ``/controller/<ax>``) -> which of its series the family's
    panel shows (its ``visible_series``); families with no series are left out."""
    out: dict[str, dict[str, tuple[bool, ...]]] = {}
    entities = (CONTROLLER, *(f"{CONTROLLER}/{ax}" for ax in AXES))
    for family in (*FAMILIES, OTHER):
        masks = {}
        for entity in entities:
            mask = tuple(family_of(name) is family for name in layout.get(entity, ()))
            if any(mask):
                masks[entity] = mask
        if masks:
            out[family.key] = masks
    return out


def fill_display(blocks: dict[str, np.ndarray], layout: Layout, recipe: Recipe) -> None:
    """Write the display series into the (N, S_SI + S_display) ``blocks`` of the SI entities
    (columns after the ``layout`` keys; one multiply per series)."""
    for entity, series in recipe.items():
        block = blocks.get(entity)
        if block is None:
            continue
        base = len(layout[entity])
        for m, (col, factor, _) in enumerate(series):
            if col is None:
                block[:, base + m] = factor
            else:
                np.multiply(block[:, col], factor, out=block[:, base + m])


def recipe_widths(recipe: Recipe) -> dict[str, int]:
    """Display series per SI entity."""
    return {entity: len(series) for entity, series in recipe.items()}


# ---------------------------------------------------------------------- the summary table
#: Beyond this magnitude a summary cell is written in 4 significant digits (1.5e+307, not
#: the 308 digits of a fixed-point format, which pushed the table 600 columns wide).
_FIXED_UP_TO = 1e9


def _pair(values: Sequence[float], fmt: str, scale: float = 1.0) -> tuple[str, str]:
    cells = [float(v) * scale for v in values]
    return tuple((fmt if abs(x) < _FIXED_UP_TO or not math.isfinite(x) else "{:.4g}").format(x)
                 for x in cells)  # type: ignore[return-value]


def summary_rows(s: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The per-axis rows of a run summary (``twin.run.loop.summarize``), as printed by
    ``heli2dof simulate`` and shown in the results panel: (label, pitch, yaw)."""
    u = ANGLE_UNIT
    rows = [
        (f"k_a [{u}]", *_pair(s["k_a"], "{:.3f}", DEG_PER_RAD)),
        (f"RMS error [{u}]", *_pair(s["rms_error_rad"], "{:.4f}", DEG_PER_RAD)),
        (f"max |error| [{u}]", *_pair(s["max_abs_error_rad"], "{:.4f}", DEG_PER_RAD)),
        ("max |error| / k_a", *_pair(s["max_error_over_ka"], "{:.4f}")),
        ("input TV sum|dtau| [V]", *_pair(s["input_total_variation"], "{:.1f}")),
        ("max |u_d| [V]", *_pair(s["max_abs_u_d"], "{:.2f}")),
        ("max |tau| [V]", *_pair(s["max_abs_tau"], "{:.2f}")),
    ]
    return rows


def _md_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_md_value(v) for v in value) + "]"
    return str(value)


def _reference_text(ref: Any) -> str:
    if isinstance(ref, dict) and "amplitude" in ref:
        amp = [float(a) * DEG_PER_RAD for a in ref["amplitude"]]
        return (f"{ref.get('name', '?')}, amplitude {amp[0]:.3g} / {amp[1]:.3g} {ANGLE_UNIT}"
                f" (pitch / yaw), {float(ref.get('frequency_hz', float('nan'))):.4g} Hz")
    return f"`{_md_value(ref)}`"


def summary_markdown(meta: dict[str, Any], summary: dict[str, Any] | None = None,
                     outcome: dict[str, Any] | None = None) -> str:
    """The results panel: the summary table, the stop and the run's parameters (markdown).

    Parameters
    ----------
    meta
        ``/meta/run``.
    summary
        ``twin.run.loop.summarize`` of the run, or None while it runs.
    outcome
        ``/meta/outcome`` (stop reason, wall time), or None while it runs.
    """
    plant = (meta.get("plant") or {}).get("name", "?")
    nominal = (meta.get("nominal") or {}).get("name", "?")
    lines = [f"## {meta.get('controller', '?')} on {plant}", ""]
    if summary is None:
        lines += ["*running: the results appear when the run stops*", ""]
    else:
        stop = summary.get("stop_reason", "?")
        # the named outcome (twin.run.metrics.run_outcome) beside the stop: a run that ran to
        # its end may still be "breached" or "degraded"; recordings before it have none
        verdict = summary.get("outcome")
        lines += [f"**stop:** {'completed' if not summary.get('stopped_early') else stop}"
                  f" after {summary['duration_s']:.3f} s ({counted(summary['steps'], 'step')}); "
                  + ("" if verdict is None else f"**outcome:** {verdict}; ")
                  + f"**constraint breaches:** {summary['constraint_breaches']}", "",
                  "| | pitch | yaw |", "|---|---:|---:|"]
        lines += [f"| {label.replace('|', chr(92) + '|')} | {p} | {y} |"
                  for label, p, y in summary_rows(summary)]
        lines.append("")
    if outcome and outcome.get("error"):
        lines += [f"**error:** `{outcome['error']}`", ""]
    settings = meta.get("controller_settings") or {}
    lines += ["### parameters", "",
              f"- **plant / nominal:** {plant} / {nominal}",
              f"- **rig:** `{meta.get('rig')}`, backlash {'on' if meta.get('backlash') else 'off'}"
              f", {1.0 / float(meta.get('control_period_s') or 1.0):.0f} Hz",
              f"- **reference:** {_reference_text(meta.get('reference'))}",
              f"- **k_a [{ANGLE_UNIT}]:** "
              f"{_md_value([v * DEG_PER_RAD for v in meta.get('k_a') or []])}",
              f"- **seed:** {meta.get('seed')}; **version:** {meta.get('version')}; "
              f"**commit:** `{str(meta.get('git_commit'))[:12]}`", "",
              "| setting | value |", "|---|---|"]
    lines += [f"| {k} | `{_md_value(v)}` |" for k, v in settings.items()]
    lines += ["", f"Signals are SI; plots show angles in {ANGLE_UNIT}. Full metadata: "
              "`/meta/run`."]
    return "\n".join(lines)
