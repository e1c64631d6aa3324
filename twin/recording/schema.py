"""Names of a heli2dof recording: application id, layout tag, timelines, entity paths and
series keys (shared by the writer, the blueprint and the reader; the table is
``docs/recording.md``)."""

from __future__ import annotations

__all__ = ["APP_ID", "SCHEMA", "TIME", "STEP", "AXES", "STATE_NAMES", "META_RUN",
           "META_OUTCOME", "META_TEXT", "META_LAYOUT", "Layout", "TRACKING_SERIES",
           "RATE_SERIES", "ERROR_SERIES", "INPUT_SERIES", "TIMING_SERIES", "LOOP_SERIES",
           "CONTROLLER", "LAYOUT_DOC", "column_name", "ROTOR_SERIES", "SCHEMAS_READ",
           "DISPLAY_HOSTS", "SCHEMA_3", "grown_layout",
           "SCHEMA_2", "DERIVED", "HOSTED", "stored_layout", "signal_of", "split_key"]

#: rerun application id of every heli2dof recording.
APP_ID = "heli2dof"
#: Version tag of the entity layout, stored in ``/meta/run`` and ``/meta/layout``.
#: ``/4``: as ``/3``, but the viewer's display series ride in entities of their own
#: (:data:`DISPLAY_HOSTS`), written every ``DISPLAY_EVERY``-th step and at the last one;
#: ``/3``: the rows hold the stored series of :func:`stored_layout` (``/meta/layout``'s
#: ``stored_json``), the display series after them, the reader rebuilds the :data:`DERIVED`
#: ones; ``/2`` (before 2026-12-21): every SI series in its own entity's rows.
SCHEMA = "heli2dof.recording/4"
SCHEMA_3 = "heli2dof.recording/3"
SCHEMA_2 = "heli2dof.recording/2"
#: The layout tags the reader accepts.
SCHEMAS_READ = (SCHEMA, SCHEMA_3, SCHEMA_2)
#: Timeline names: run time (duration, s) and control-step index (sequence).
TIME, STEP = "time", "step"
#: Axis names in state/summary order [pitch, yaw].
AXES = ("pitch", "yaw")
#: Names of the four state components [theta, psi, theta_dot, psi_dot].
STATE_NAMES = ("pitch", "yaw", "pitch_rate", "yaw_rate")
#: Entity paths of the static metadata (JSON strings).
META_RUN, META_OUTCOME, META_TEXT = "/meta/run", "/meta/outcome", "/meta/description"
#: Static ``layout_json``: entity path -> series keys, and ``schema``.
META_LAYOUT = "/meta/layout"

#: Entity path -> series keys, in the order of the values of each row.
Layout = dict[str, tuple[str, ...]]

#: Series of the fixed per-axis entities (``true`` is left out for a real rig).
TRACKING_SERIES = ("true", "measured", "y_d", "upper", "lower")
RATE_SERIES = ("true", "measured", "y_d")
ERROR_SERIES = ("z1", "upper", "lower")
INPUT_SERIES = ("u_d", "u_sent", "tau")
TIMING_SERIES = ("compute_s", "period_s")
LOOP_SERIES = ("t", "seq")
#: Series of ``/rotor/<ax>`` (the main rotor on the pitch channel, the tail on yaw), where
#: the rig measures its rotor speeds.
ROTOR_SERIES = ("measured",)
#: Entity of the scalar (one value per step) controller diagnostics.
CONTROLLER = "/controller"

#: SI series of an entity family that a ``/3`` file does not store: the reader rebuilds them,
#: bit for bit, from the stored ones and k_a (``/meta/layout``'s ``derived_json``):
#: ``/tracking/<ax>``: upper = y_d + k_a, lower = y_d - k_a; ``/error/<ax>``: z1 = measured
#: - y_d, upper = k_a, lower = -k_a (constants).
DERIVED = {"/tracking": ("upper", "lower"), "/error": ("z1", "upper", "lower")}
#: Entities whose series ride in a host entity's rows in a ``/3`` file (an entity costs a row
#: id, both timelines and a list offset per row, 36 B, about as much as 4 float64 values):
#: entity -> host. Every stored series of the run in ``/run``: the angle and input series of
#: both axes, the loop's own, the rotor speeds, the flags and the controller's scalar and
#: [pitch, yaw] diagnostics (before 2026-12-21 04:30 the axes' in ``/pitch`` and ``/yaw``;
#: before 2026-12-21 07:30 the controller's in ``/controller`` and ``/controller/<ax>``:
#: every entity row costs 36 B that rerun compresses and copies). The viewer's panels show
#: their part of a host (a ``visible_series`` override) under their own names (a ``names``
#: override, the rest one hidden entry). A host's series are in the order of
#: :func:`stored_layout`; a series that first appears mid-run (a flag, a diagnostic, the
#: rotor speeds) is appended (:func:`grown_layout`), so that the rows sent before it read
#: right. A diagnostic of another length keeps its own entity.
HOSTED = {**{f"{family}/{ax}": "/run" for ax in AXES
             for family in ("/tracking", "/rate", "/error", "/input", "/rotor")},
          "/reference/accel": "/run", "/timing": "/run", "/loop": "/run", "/flags": "/run",
          CONTROLLER: "/run", **{f"{CONTROLLER}/{ax}": "/run" for ax in AXES}}
#: The fixed series of ``/run``, in the order of the run log's columns
#: (:data:`twin.run.runlog.ROW_LAYOUT`: the rows are then gathered by a few block copies),
#: then its sequence numbers; the flags and the diagnostics follow.
_RUN_ORDER = (("/loop", "t"),
              *((f"/{fam}/{ax}", "measured") for fam in ("tracking", "rate") for ax in AXES),
              *((f"/{fam}/{ax}", "true") for fam in ("tracking", "rate") for ax in AXES),
              *((f"/{fam}/{ax}", "y_d") for fam in ("tracking", "rate") for ax in AXES),
              *(("/reference/accel", ax) for ax in AXES),
              *((f"/input/{ax}", key) for key in ("u_d", "u_sent") for ax in AXES),
              *((f"/rotor/{ax}", "measured") for ax in AXES),
              ("/timing", "compute_s"), ("/timing", "period_s"),
              *((f"/input/{ax}", "tau") for ax in AXES), ("/loop", "seq"))


#: Host entity -> the entity that holds its display series (``/4``): the viewer's degree
#: copies are not signals, so they go at a lower rate in rows of their own (the reader
#: ignores these entities: it reads only ``stored_json``'s). A host not listed carries its
#: display series after its stored ones in its own rows (``/3``). (Before 2026-12-21 04:30:
#: ``/pitch`` -> ``/display/pitch``, ``/yaw`` -> ``/display/yaw``; the reader reads both.)
DISPLAY_HOSTS = {"/run": "/display"}


def stored_layout(layout: Layout) -> Layout:
    """The entities a ``/3`` file's rows hold and their stored series, in row order, for
    the SI ``layout``: its series less the :data:`DERIVED` ones; those of a :data:`HOSTED`
    entity in its host's rows, as full signal names (``/tracking/pitch:y_d``: a key that
    starts with ``/``): ``/run``'s fixed series in the run log's column order, then the
    flags, the [pitch, yaw] diagnostics (name by name, pitch then yaw) and the scalar ones.
    The viewer's display series follow each entity's stored ones."""
    out: Layout = {}
    for entity, keys in layout.items():    # a host where its first member is
        host = HOSTED.get(entity)
        if host is None:
            out[entity] = _kept(entity, keys)
        elif host not in out:
            out[host] = _host_keys(host, layout)
    return out


def _host_keys(host: str, layout: Layout) -> tuple[str, ...]:
    """The stored series of ``host``'s members in ``layout``, as full names, in row order."""
    kept = {member: _kept(member, layout[member]) for member, h in HOSTED.items()
            if h == host and member in layout}
    fixed = [(e, k) for e, k in _RUN_ORDER if k in kept.get(e, ())]
    flags = [("/flags", k) for k in kept.get("/flags", ())]
    pairs = [(f"{CONTROLLER}/{ax}", k) for k in kept.get(f"{CONTROLLER}/{AXES[0]}", ())
             for ax in AXES]
    rest = [(e, k) for e, keys in kept.items() for k in keys]
    return tuple(dict.fromkeys(column_name(e, k) for e, k in (*fixed, *flags, *pairs, *rest)))


def grown_layout(previous: Layout, now: Layout) -> Layout:
    """``now`` (a :func:`stored_layout`) with every entity's series of ``previous`` first,
    in their order, and its new ones after them: rows sent before a series appeared keep
    their columns."""
    out: Layout = {}
    for entity, keys in previous.items():
        old = set(keys)
        out[entity] = (*keys, *(k for k in now.get(entity, ()) if k not in old))
    for entity, keys in now.items():
        if entity not in out:
            out[entity] = keys
    return out


def _kept(entity: str, keys: tuple[str, ...]) -> tuple[str, ...]:
    """An entity's series less its :data:`DERIVED` ones."""
    skip = DERIVED.get(entity.rpartition("/")[0], ())
    return tuple(k for k in keys if k not in skip)


def split_key(entity: str, key: str) -> tuple[str, str]:
    """(SI entity, series key) of a key of a file entity's rows (a hosted one's full name,
    or an own key)."""
    if key.startswith("/"):
        source, _, leaf = key.partition(":")
        return source, leaf
    return entity, key


def signal_of(entity: str, key: str) -> str:
    """The signal a stored series of ``entity`` is: its key, or a hosted one's full name."""
    return key if key.startswith("/") else column_name(entity, key)


#: One line per entity (the table of docs/recording.md, in short).
LAYOUT_DOC = {
    "/tracking/<ax>": "[true, measured, y_d, upper, lower]: angle, reference, y_d +- k_a (rad)",
    "/rate/<ax>": "[true, measured, y_d]: angular rate and reference rate (rad/s)",
    "/reference/accel": "[pitch, yaw]: reference acceleration (rad/s^2)",
    "/error/<ax>": "[z1, upper, lower]: z1 = measured - y_d and +-k_a (rad)",
    "/input/<ax>": "[u_d, u_sent, tau]: commanded, sent after the safety layer, applied (V)",
    "/rotor/<ax>": "[measured]: rotor speed, main (pitch) and tail (yaw) rotor (rad/s), "
                   "where the rig has tachometers",
    "/controller": "[<name>, ...]: the scalar diagnostics (ANNIBOCC: w_norm, V, V_w)",
    "/controller/<ax>": "[<name>, ...]: the [pitch, yaw] diagnostics, this axis (z1, alpha...)",
    "/controller/<name>": "[0, 1, ...]: a diagnostic of another length",
    "/flags": "[armed, saturated, watchdog, ...]: HAL status bits as 0/1",
    "/timing": "[compute_s, period_s]: controller compute time and loop period (s)",
    "/loop": "[t, seq]: exact float64 run time (s) and rig sequence number",
}


def column_name(entity: str, key: str) -> str:
    """Name of one signal (and export column): ``<entity path>:<series key>``."""
    return f"{entity}:{key}"

