"""``heli2dof check-rig URI``: the bring-up a lab runs on day one, one confirmed step at a time.

It works on any rig URI; on ``sim:`` it shows what a correct rig reports. Each step asks the
operator first (``--yes`` answers yes, for tests and scripted benches):

1. read the encoders at rest (the angles, their spread in counts, whether the rig is still);
2. pulse the pitch (main) motor, then the yaw (tail) motor, at a low voltage for a moment
   (until its axis has moved 9 encoder counts, 1 s at most), and report the direction each
   axis moved against the preset's signs (Kpp, Kyp; Kyy, Kpy) and, where the rig has
   tachometers, the rotor speed per volt and its sign;
3. optionally (``--yaw-turn``), with the motors off, the operator turns the yaw frame by
   hand one full revolution: the encoder counts per revolution it implies;
4. for a ``quanser:`` rig, write the mapping file the URI takes (``--map-out``, default
   ``rig-map.toml``: ``quanser:aero@0?map=rig-map.toml``) with the signs and counts found.

How a wrong direction is read: a rotor that spins backwards on its tachometer is a reversed
motor (its voltage sign is flipped); a correct rotor with the axis moving the wrong way is a
reversed encoder (its sign is flipped). Without a tachometer a wrong-way motion is taken as
the encoder's (a reversed motor on a rig resting on its stop pushes into the stop and does
not move); the report says which assumption it made.

Exit status: 0 every check passed, 1 a check failed (the report says which and what the
map file changes), 2 a usage or rig error.

Examples::

    heli2dof check-rig sim:quanser-heli --yes
    heli2dof check-rig quanser:aero@0                  # asks before each step
    heli2dof check-rig quanser:aero@0 --yaw-turn --map-out rig-map.toml
    heli2dof check-rig udpout:127.0.0.1:14560 --params quanser-heli   # a MAVLink rig
    heli2dof simulate --rig "quanser:aero@0?map=rig-map.toml" --params quanser-aero ...
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.cli.parsing import (
    CommandError,
    check_writable,
    finite_float,
    ipv6_problem,
    plain,
    positive_number,
    write_output,
)
from twin.errors import TwinError
from twin.hal.base import EnvelopeBreach, RigError

__all__ = ["add_parser", "run_check_rig", "bring_up", "BringUp", "checked_volts"]

#: An axis that moved less than this many encoder counts (or 2 mrad) did not move.
MOVED_COUNTS = 3
#: A yaw turn within this fraction of a revolution confirms the encoder's counts.
TURN_TOLERANCE = 0.02
#: Longest time a step of the bring-up may be given (--pulse-s, --settle-s, --rest-s,
#: --turn-s), s: 1e308 overflowed its sample count (exit 70), 1e9 never ended.
MAX_STEP_S = 600.0


def _step_seconds(text: str) -> float:
    """An argparse type: a bring-up step's time, > 0 and at most :data:`MAX_STEP_S`."""
    value = positive_number(text)
    if value > MAX_STEP_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_STEP_S:g} s (a step of the "
                                         f"bring-up), got {text!r}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``check-rig`` command."""
    p = sub.add_parser("check-rig", help="day-one bring-up of a rig: encoders, motors, signs",
                       description=plain(__doc__))
    p.add_argument("uri", metavar="URI", help="the rig: quanser:aero@0, sim:quanser-heli, ...")
    p.add_argument("--params", default=None, metavar="PRESET|FILE.toml",
                   help="a MAVLink rig's parameters, compared with the profile it states at "
                        "open (default paper; sim: and quanser: URIs name their own)")
    p.add_argument("--yes", action="store_true",
                   help="answer yes to every confirmation (tests, scripted benches)")
    p.add_argument("--volts", type=finite_float, nargs=2, default=None, metavar=("VP", "VY"),
                   help="pulse voltages, V, each within the motor's voltage limit (a larger "
                        "one is refused before the rig is opened: the rig would clamp it; "
                        "default: a quarter of each motor's limit, at least 2 V; the pitch "
                        "pulse raised to 1.25x the voltage that holds the beam at rest where "
                        "gravity needs it, at most 3/4 of the limit; a preset without a "
                        "limit, a simulated plant: a quarter of 24 V, the pitch raised up to "
                        "3/4 of 256 V)")
    p.add_argument("--pulse-s", type=_step_seconds, default=1.0, metavar="S",
                   help="longest pulse, s (a pulse ends once its axis has moved 9 counts)")
    p.add_argument("--settle-s", type=_step_seconds, default=1.0, metavar="S",
                   help="time at 0 V after each pulse, s")
    p.add_argument("--rest-s", type=_step_seconds, default=0.5, metavar="S",
                   help="how long the encoders are read at rest, s")
    p.add_argument("--yaw-turn", action="store_true",
                   help="also measure counts/rev from a hand-turned yaw revolution")
    p.add_argument("--turn-s", type=_step_seconds, default=30.0, metavar="S",
                   help="longest wait for the hand turn, s")
    p.add_argument("--map-out", type=Path, default=Path("rig-map.toml"), metavar="FILE.toml",
                   help="mapping file written for a quanser: rig")
    p.add_argument("--report", type=Path, default=None, metavar="PATH.json",
                   help="also write the report as JSON")
    p.set_defaults(func=run_check_rig)
    return p


@dataclass
class BringUp:
    """What the bring-up found (the JSON report)."""

    uri: str
    preset: str
    rest: dict[str, Any] = field(default_factory=dict)
    pulses: dict[str, dict[str, Any]] = field(default_factory=dict)
    yaw_turn: dict[str, Any] | None = None
    checks: list[tuple[str, bool, str]] = field(default_factory=list)
    map_changes: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(ok for _, ok, _ in self.checks)

    def as_dict(self) -> dict[str, Any]:
        return {"uri": self.uri, "preset": self.preset, "rest": self.rest,
                "pulses": self.pulses, "yaw_turn": self.yaw_turn,
                "checks": [{"check": c, "ok": ok, "detail": d} for c, ok, d in self.checks],
                "map_changes": self.map_changes, "passed": self.passed}


def _sign(x: float) -> int:
    return 1 if x > 0 else (-1 if x < 0 else 0)


def _hold_volts(params: Any) -> float:
    """The pitch voltage that holds the beam at its rest pose against gravity, through the
    gear backlash (kappa (V - B1), eq. 1), V; 0 where the motor does not lift it."""
    if params.Kpp <= 0:
        return 0.0
    torque = params.m * params.g * params.L * math.cos(params.rest_pitch)
    return max(torque / params.Kpp / params.kappa + max(params.B1, 0.0), 0.0)


def _pulse_volts(params: Any) -> tuple[float, float]:
    """A quarter of each motor's voltage limit (at least 2 V); the pitch pulse raised to 1.25x
    :func:`_hold_volts`, never above three quarters of the limit.

    A preset without a limit: the quarter of a 24 V bench amplifier's, and the pitch raised
    up to three quarters of the MAVLink full scale (256 V). Such a preset is a simulated
    plant (a real rig has a limit, which its profile states) and its beam does not leave
    the stop below the hold voltage: the paper's needs 64.9 V (Kpp = 0.0011 N m/V against
    m g L cos(-40.5 deg) = 0.057 N m), which a cap of 18 V (3/4 of 24 V) never reached.
    """
    from twin.hal.mavlink.profile import full_scale

    limits = np.asarray(params.voltage_limits, dtype=float)
    lim = np.minimum(limits, 24.0)
    low = np.maximum(2.0, 0.25 * lim)
    cap = np.where(np.isfinite(limits), lim, full_scale(limits))   # the pitch raise's
    vp = min(max(float(low[0]), 1.25 * _hold_volts(params)), 0.75 * float(cap[0]))
    vy = min(float(low[1]), 0.75 * float(lim[1]))
    return vp, vy


def checked_volts(params: Any, volts: tuple[float, float]) -> tuple[float, float]:
    """``volts`` (V) if each is finite and within its motor's voltage limit (an unlimited
    preset: the MAVLink full scale, 256 V), so that a pulse is applied as reported.

    Raises
    ------
    CommandError
        A voltage is not finite, or beyond its limit: the rig (or the safety layer) would
        clamp it, and the report would name a pulse the motor never got.
    """
    from twin.hal.mavlink.profile import full_scale

    cap = np.minimum(full_scale(params.voltage_limits), params.voltage_limits)
    for axis, v, c in zip(("pitch", "yaw"), volts, cap, strict=True):
        if not math.isfinite(v):
            raise CommandError(f"--volts: the {axis} pulse must be finite, got {v!r}")
        if abs(v) > c:
            raise CommandError(
                f"--volts: the {axis} pulse {v:+g} V is beyond the {axis} motor's limit "
                f"+-{c:g} V of {params.name}: the rig would clamp it (a bring-up pulse is "
                "a small voltage; the default is a quarter of the limit)")
    return float(volts[0]), float(volts[1])


def _samples(rig: Any, n: int, volts: tuple[float, float] | None,
             out: list[Any] | None = None) -> list[Any]:
    """``n`` (sample, rotor speed) pairs, writing ``volts`` after each read (None: no
    writes); appended to ``out`` as they come (kept if the rig stops midway)."""
    out = [] if out is None else out
    for _ in range(n):
        s = rig.read()
        out.append((s, np.full(2, np.nan) if s.rotor_speed is None
                    else np.asarray(s.rotor_speed, dtype=float)))
        if volts is not None:
            rig.write(np.array(volts))
    return out


def bring_up(rig: Any, uri: str, *, ask: Callable[[str], bool], say: Callable[[str], None],
             volts: tuple[float, float] | None = None, pulse_s: float = 1.0,
             settle_s: float = 1.0, rest_s: float = 0.5, yaw_turn: bool = False,
             turn_s: float = 30.0, wait_done: Callable[[], bool] | None = None,
             can_turn: bool = True) -> BringUp:
    """Run the bring-up on ``rig`` (a :class:`~twin.hal.safety.SafeRig`, not yet open).

    ``ask(question)`` confirms a step (False skips it and what depends on it); ``say``
    prints; ``wait_done()`` is polled during the yaw turn and returns True once the operator
    says the turn is done (None: wait ``turn_s``); ``can_turn`` False skips the turn (the
    twin has no hands). The rig is disarmed and closed on return.

    Raises
    ------
    CommandError
        ``volts`` holds a non-finite voltage or one beyond its motor's limit
        (:func:`checked_volts`), before anything is asked or sent.
    """
    from twin.hal.quanser import QuanserRig

    p = rig.params
    res = p.encoder_resolution
    # a quanser: board has a wiring map (its encoder quanta, and what this check corrects)
    qmap = rig.rig.qmap if isinstance(rig.rig, QuanserRig) else None
    quanta = np.array(qmap.quanta) if qmap is not None else np.where(res > 0, res, 2e-3 / 3)
    moved = MOVED_COUNTS * quanta
    report = BringUp(uri=uri, preset=p.name)
    vp, vy = checked_volts(p, volts) if volts is not None else _pulse_volts(p)
    if not ask(f"Open {uri}? The rig must rest at its rest pose (pitch "
               f"{math.degrees(p.rest_pitch):.1f} deg for {p.name}), hands clear."):
        return report
    rig.open()
    try:
        # 1. encoders at rest
        _check_rest(rig, report, quanta, rest_s, say)
        # 2. one pulse per motor
        expected = {"pitch": (_sign(p.Kpp), _sign(p.Kyp)), "yaw": (_sign(p.Kpy), _sign(p.Kyy))}
        rig.arm()
        for axis, (i, v) in (("pitch", (0, vp)), ("yaw", (1, vy))):
            if ask(f"Pulse the {axis} motor at {v:+.1f} V for {pulse_s} s?"):
                pulse = _run_pulse(rig, axis, i, v, moved[i], pulse_s, settle_s, say)
                _judge_pulse(report, pulse, expected[axis][i], moved[i], rig.period, say,
                             lift_v=_hold_volts(p) if i == 0 else 0.0)
        rig.disarm()
        # 3. the hand-turned yaw revolution
        if yaw_turn and not can_turn:
            say("yaw turn skipped: this rig cannot be turned by hand (the twin)")
        elif yaw_turn and ask("Motors are off. Turn the yaw frame by hand exactly one "
                            "revolution (either way) and hold it; confirm when done."):
            _check_yaw_turn(rig, report, qmap, turn_s, wait_done, say)
    finally:
        _disarm_and_close(rig, say)
    return report


def _check_rest(rig: Any, report: BringUp, quanta: np.ndarray, rest_s: float,
                say: Callable[[str], None]) -> None:
    """Step 1: read the encoders at rest; they are still if they spread by <= 2 counts."""
    rest = _samples(rig, max(2, round(rest_s / rig.period)), None)
    ang = np.array([s.state[:2] for s, _ in rest])
    spread = (ang.max(0) - ang.min(0)) / quanta
    still = bool(np.all(spread <= 2.0))
    report.rest = {"pitch_rad": float(ang[:, 0].mean()), "yaw_rad": float(ang[:, 1].mean()),
                   "spread_counts": spread.round(1).tolist(), "still": still}
    say(f"at rest: pitch {math.degrees(ang[:, 0].mean()):+.2f} deg, yaw "
        f"{math.degrees(ang[:, 1].mean()):+.2f} deg, spread {spread[0]:.0f} / "
        f"{spread[1]:.0f} counts -> {'still' if still else 'MOVING'}")
    report.checks.append(("encoders at rest", still,
                          f"spread {spread.tolist()} counts over {rest_s} s"))


@dataclass
class _Pulse:
    """One motor pulse as read: the samples during it and after it at 0 V."""

    axis: str
    index: int          # 0 pitch, 1 yaw
    volts: float
    start: np.ndarray   # angles when it began, rad
    drift: np.ndarray   # rates when it began, rad/s
    during: list[Any]
    after: list[Any]
    breach: str | None  # the safety layer's message, if it stopped the pulse


def _run_pulse(rig: Any, axis: str, i: int, v: float, moved: float, pulse_s: float,
               settle_s: float, say: Callable[[str], None]) -> _Pulse:
    """Step 2, on the rig: ``v`` volts on motor ``i`` until its axis has clearly moved
    (``pulse_s`` at most), then ``settle_s`` at 0 V. A breach of the safety envelope ends
    the pulse; the rig is let come to rest and armed again."""
    T = rig.period
    command = (v, 0.0) if i == 0 else (0.0, v)
    first = rig.read()
    pulse = _Pulse(axis, i, v, first.state[:2].copy(), first.state[2:].copy(), [], [], None)
    rig.write(np.zeros(2))
    try:
        # the pulse ends at pulse_s, or as soon as its axis has clearly moved
        for _ in range(max(1, round(pulse_s / T))):
            _samples(rig, 1, command, pulse.during)
            if abs(pulse.during[-1][0].state[i] - pulse.start[i]
                   - pulse.drift[i] * T * len(pulse.during)) >= 3 * moved:
                break
        _samples(rig, max(1, round(settle_s / T)), (0.0, 0.0), pulse.after)
    except EnvelopeBreach as exc:   # the safety layer disarmed the rig
        pulse.breach = str(exc)
        say(f"{axis} pulse stopped by the safety layer: {exc}")
        _samples(rig, max(1, round(settle_s / T)), None)   # let it come to rest
        rig.arm()
    return pulse


def _judge_pulse(report: BringUp, pulse: _Pulse, exp_own: int, moved: float, T: float,
                 say: Callable[[str], None], lift_v: float = 0.0) -> None:
    """Step 2, the verdict: which way each axis moved, and the rotor's speed and sign
    (``lift_v``, V: the voltage below which the pulse cannot move its axis off the stop)."""
    axis, i, v, during = pulse.axis, pulse.index, pulse.volts, pulse.during
    if not during:
        report.checks.append((f"{axis} pulse", False, pulse.breach or "no sample"))
        return
    # the displacement the pulse caused: the motion already under way (a swing
    # left by the pulse before) is extrapolated and taken out
    t = T * np.arange(1, len(during) + len(pulse.after) + 1)[:, None]
    path = (np.array([s.state[:2] for s, _ in during + pulse.after])
            - pulse.start - pulse.drift * t)
    peak = path[np.argmax(np.abs(path), axis=0), [0, 1]]
    speed = during[-1][1]
    rotor = float(speed[i]) if np.isfinite(speed[i]) else None
    own = peak[i]
    report.pulses[axis] = {"volts": v, "peak_pitch_rad": float(peak[0]),
                           "peak_yaw_rad": float(peak[1]), "expected_sign": exp_own,
                           "rotor_speed_rad_s": rotor,
                           "rotor_rad_s_per_v": None if rotor is None else rotor / v}
    say(f"{axis} pulse {v:+.1f} V: pitch moved {math.degrees(peak[0]):+.2f} deg, yaw "
        f"{math.degrees(peak[1]):+.2f} deg (expected {axis} "
        f"{'+' if exp_own > 0 else '-'})"
        + ("" if rotor is None else f"; rotor {rotor:+.1f} rad/s "
           f"({rotor / v:+.2f} rad/s per V)"))
    motor_reversed = rotor is not None and _sign(rotor) != _sign(v)
    if rotor is not None:
        report.checks.append((f"{axis} tachometer sign", not motor_reversed,
                              f"{rotor:+.1f} rad/s for {v:+.1f} V"))
    if not abs(own) >= moved:   # (a NaN reading did not move either)
        why = ("the rotor spins backwards: motor polarity reversed (it pushed the "
               "rig into its stop)" if motor_reversed else
               f"the pulse {v:+.1f} V is below the {lift_v:.1f} V that holds the beam at "
               "rest against gravity: it cannot lift it off the stop (raise it: --volts)"
               if abs(v) < lift_v else
               "motor not enabled or not wired, or the pulse is too weak (--volts)")
        if motor_reversed:
            report.map_changes.setdefault("voltage_signs", {})[axis] = -1
        report.checks.append((f"{axis} motor moves its axis", False,
                              f"{axis} moved {own:+.4f} rad: {why}"))
        return
    _judge_direction(report, pulse, own, exp_own, rotor, motor_reversed)


def _judge_direction(report: BringUp, pulse: _Pulse, own: float, exp_own: int,
                     rotor: float | None, motor_reversed: bool) -> None:
    """Step 2, an axis that moved: a reversed motor or a reversed encoder, and the map's
    correction for it."""
    axis, v = pulse.axis, pulse.volts
    ok = _sign(own) == exp_own
    detail = f"{axis} moved {own:+.4f} rad for {v:+.1f} V"
    if motor_reversed:
        report.map_changes.setdefault("voltage_signs", {})[axis] = -1
        detail += "; the rotor spins backwards: motor polarity reversed"
        ok = False
        if _sign(own) == exp_own:   # the reversed motor moved it the right way
            report.map_changes.setdefault("encoder_signs", {})[axis] = -1
    elif not ok:
        report.map_changes.setdefault("encoder_signs", {})[axis] = -1
        detail += ("; the encoder reads backwards" + (
            "" if rotor is not None else " (assumed: no tachometer to tell a "
            "reversed motor)"))
    if pulse.breach is not None:
        detail += f"; the reading left the safety envelope ({pulse.breach})"
    report.checks.append((f"{axis} direction matches {report.preset}", ok, detail))


def _check_yaw_turn(rig: Any, report: BringUp, qmap: Any, turn_s: float,
                    wait_done: Callable[[], bool] | None, say: Callable[[str], None]) -> None:
    """Step 3: the yaw angle read over one hand-turned revolution, and the encoder counts
    per revolution it implies."""
    p = rig.params
    psi0 = float(rig.read().state[1])
    psi = psi0
    # the wait counted in the rig's samples, like every step here: on a rig that paces its
    # reads it is turn_s of the operator's time; a fake or sim board is not timed by how
    # fast a loaded machine reads it (a wall-clock wait there read part of the turn only)
    for _ in range(max(1, round(turn_s / rig.period))):
        psi = float(rig.read().state[1])
        if wait_done is not None and wait_done():
            break
    turns = abs(psi - psi0) / (2.0 * math.pi)
    counts_map = qmap.counts_per_rev[1] if qmap is not None else (
        p.encoder_counts_yaw or 0)
    implied = round(counts_map * turns) if counts_map else None
    ok = abs(turns - 1.0) <= TURN_TOLERANCE
    report.yaw_turn = {"turns_read": turns, "counts_per_rev_mapped": counts_map,
                       "counts_per_rev_implied": implied}
    say(f"yaw turn: read {turns:.3f} revolutions -> {implied} counts/rev implied "
        f"(mapped {counts_map})")
    report.checks.append(("yaw counts per revolution", ok,
                          f"one hand turn read as {turns:.3f} rev"))
    if not ok and implied and turns > 0.5:
        report.map_changes["counts_per_rev_yaw"] = implied


def _disarm_and_close(rig: Any, say: Callable[[str], None]) -> None:
    """Disarm and close the rig, whatever stopped the bring-up; report what fails."""
    try:
        try:
            rig.disarm()
        except (RigError, TwinError, OSError) as exc:   # the rig may be why we stopped
            say(f"disarm failed: {exc}")
    finally:
        try:
            rig.close()
        except (RigError, TwinError, OSError) as exc:
            say(f"close failed: {exc}")


def _corrected_map(qmap: Any, changes: dict[str, Any]) -> Any:
    fields: dict[str, Any] = {}
    for name in ("encoder_signs", "voltage_signs"):
        flips = changes.get(name, {})
        if flips:
            base = list(getattr(qmap, name))
            for axis in flips:
                i = 0 if axis == "pitch" else 1
                base[i] = -base[i]
            fields[name] = tuple(base)
    if "counts_per_rev_yaw" in changes:
        fields["counts_per_rev"] = (qmap.counts_per_rev[0], changes["counts_per_rev_yaw"])
    return qmap.replace(**fields) if fields else qmap


def _check_params_option(uri: str, params: str | None) -> None:
    """Refuse ``--params`` beside a URI that names its own set (``sim:PRESET``, any
    ``quanser:``): it was ignored without a word (``sim:`` alone takes it)."""
    if params is None:
        return
    named = uri[len("sim:"):].partition("?")[0] if uri.startswith("sim:") else ""
    if named:
        raise CommandError(f"{uri} and --params {params} name two parameter sets for the "
                           f"twin: give one ({uri}, or sim: --params {params})")
    if uri.startswith("quanser:"):
        raise CommandError(f"--params {params}: a quanser: rig takes its parameters from its "
                           "URI (?preset=) or its map (?map=), not --params")


def _ask(question: str, yes: bool) -> bool:
    """Print ``question`` and read the operator's answer: True for y/yes (or ``--yes``)."""
    print(f"\n{question}")
    if yes:
        print("  [--yes] yes")
        return True
    try:
        return input("  continue? [y/N] ").strip().lower() in ("y", "yes")
    except EOFError:   # the terminal closed its input (Ctrl-D): no answer is a no
        print("\n  [end of input] no")
        return False


def run_check_rig(args: argparse.Namespace) -> int:
    """Execute ``heli2dof check-rig``; returns the exit status."""
    from twin.hal import open_rig
    from twin.hal.quanser_maps import map_to_toml

    if not args.yes and not sys.stdin.isatty():
        raise CommandError("check-rig asks before each step: run it at a terminal, or pass "
                           "--yes to answer yes to every step")
    problem = ipv6_problem(args.uri)
    if problem is not None:
        raise CommandError(f"{args.uri}: {problem}")
    if args.report is not None:
        check_writable(args.report, "--report")
    is_quanser = args.uri.startswith("quanser:")
    _check_params_option(args.uri, args.params)
    if is_quanser:
        check_writable(args.map_out, "--map-out")
    from twin.plant.params import ParameterError

    try:
        rig = open_rig(args.uri, params=args.params)
    except ParameterError as exc:   # named with the option (or the URI) that gave the set
        raise CommandError(f"{'--params' if args.params else args.uri}: {exc}") from None
    if args.uri.startswith("sim:"):   # a correct rig starts at its rest pose
        rig = open_rig(args.uri, params=args.params,
                       initial_state=np.array([rig.params.rest_pitch, 0, 0, 0]))

    def ask(question: str) -> bool:
        return _ask(question, args.yes)

    done = threading.Event()
    wait_done = None
    if args.yaw_turn and not args.yes:
        def _wait() -> None:
            try:
                input("  press Enter when the turn is done ")
            except EOFError:
                pass
            done.set()

        def wait_done() -> bool:
            if not getattr(wait_done, "started", False):
                wait_done.started = True
                threading.Thread(target=_wait, daemon=True).start()
            return done.is_set()

    print(f"check-rig {args.uri}: preset {rig.params.name}, {1 / rig.period:g} Hz")
    report = bring_up(rig, args.uri, ask=ask, say=lambda m: print(f"  {m}"),
                      volts=None if args.volts is None else tuple(args.volts),
                      pulse_s=args.pulse_s, settle_s=args.settle_s, rest_s=args.rest_s,
                      yaw_turn=args.yaw_turn, turn_s=args.turn_s, wait_done=wait_done,
                      can_turn=not args.uri.startswith("sim:"))
    print("\nreport")
    for check, ok, detail in report.checks:
        print(f"  [{'ok' if ok else 'FAIL'}] {check}: {detail}")
    if not report.checks:
        print("  nothing checked")
    if is_quanser:
        qmap = _corrected_map(rig.rig.qmap, report.map_changes)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        header = (f"heli2dof check-rig {args.uri}, {stamp}\n"
                  + "\n".join(f"[{'ok' if ok else 'FAIL'}] {c}: {d}"
                              for c, ok, d in report.checks)
                  + f"\nuse it as: quanser:...?map={args.map_out}")
        write_output(args.map_out, map_to_toml(qmap, header), "--map-out")   # whole
        print(f"\nmapping file: {args.map_out}"
              + (f" (changed: {json.dumps(report.map_changes)})" if report.map_changes
                 else " (the map as it was: every check agreed)"))
        base = args.uri.partition("?")[0]
        print(f"  use it: heli2dof simulate --rig '{base}?map={args.map_out}' ...")
    else:
        print("\n(no mapping file: only quanser: rigs take one)")
    if args.report is not None:
        write_output(args.report, json.dumps(report.as_dict(), indent=2) + "\n", "--report")
    return 0 if report.passed and report.checks else 1
