"""The ``quanser:`` backend against a fake HIL board played by the twin (tests/fake_quanser).

The fake follows the Python HIL API as Quanser's public examples call it; these tests show
that a closed loop through ``quanser:`` equals ``sim:`` within encoder quantisation, and
that every fault (a stalled host, a board that does not open, a garbage encoder, a write
error) ends in zeroed outputs and a recorded stop reason. What only hardware can confirm
is listed in docs/quanser.md.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers import make_reference
from controllers.registry import controller_entry
from twin.hal import LinkLost, RigError, open_rig
from twin.hal.quanser_maps import QUANSER_MAPS, load_map, map_to_toml, parse_quanser_uri
from twin.hal.safety import SafeRig
from twin.hal.sim import SimRig
from twin.plant.params import resolve_params
from twin.run.loop import run_closed_loop

FAKE = Path(__file__).parent / "fake_quanser"


def _run(rig, preset: str, law: str = "lqr", duration: float = 3.0):
    p = resolve_params(preset)
    ctl = controller_entry(law).build(p.model(), p.control_period, rng=np.random.default_rng(0))
    return run_closed_loop(ctl, rig, make_reference("paper"), duration)


def _sim_like(qmap_name: str) -> SafeRig:
    """``sim:`` of the map's preset with the map's encoders, started at the map's rest pose."""
    qmap = QUANSER_MAPS[qmap_name]
    p = resolve_params(qmap.preset)
    p = p.replace(encoder_counts_pitch=qmap.counts_per_rev[0],
                  encoder_counts_yaw=qmap.counts_per_rev[1])
    rest = qmap.rest_pose if qmap.rest_pose is not None else (p.rest_pitch, 0.0)
    return SafeRig(SimRig(p, initial_state=np.array([rest[0], rest[1], 0.0, 0.0])))


def test_open_without_the_sdk_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    rig = open_rig("quanser:aero@0")   # constructing needs no SDK
    with pytest.raises(RigError, match="quanser.hardware") as exc:
        rig.open()
    assert "Quanser SDK" in str(exc.value) and "quanser_sdk_linux" in str(exc.value)


def test_uri_forms_name_their_board_channels_and_options(tmp_path: Path) -> None:
    aero, ident, wd = parse_quanser_uri("quanser:aero@0", {})
    assert (aero.board_type, aero.encoder_channels, ident, wd) == (
        "quanser_aero_usb", (2, 3), "0", 0.1)
    assert parse_quanser_uri("quanser:aero2@1", {})[0].counts_per_rev == (2880, 4096)
    heli, ident, _ = parse_quanser_uri("quanser:heli@q8_usb:0", {"gain": (2.0,)})
    assert (heli.board_type, heli.amplifier_gain, ident) == ("q8_usb", (2.0, 2.0), "0")
    generic, ident, wd = parse_quanser_uri(
        "quanser:q2_usb:0", {"preset": "quanser-heli", "encoders": (1, 0), "signs": (-1, 1),
                             "watchdog_ms": 50.0})
    assert (generic.board_type, generic.encoder_channels, generic.encoder_signs,
            generic.counts_per_rev, wd) == ("q2_usb", (1, 0), (-1, 1), (4096, 8192), 0.05)
    path = tmp_path / "rig-map.toml"
    path.write_text(map_to_toml(aero.replace(encoder_signs=(-1, 1)), "check-rig"))
    assert load_map(path, aero).encoder_signs == (-1, 1)
    assert open_rig(f"quanser:aero@0?map={path}").rig.qmap.encoder_signs == (-1, 1)
    path.write_bytes(b"garbage [[[ \x00\xff")      # not text: named, not an internal error
    with pytest.raises(RigError, match="rig-map.toml: not valid TOML"):
        load_map(path, aero)
    for uri, culprit in (("quanser:aeroo@0", "aeroo"), ("quanser:aero@", "identifier"),
                         ("quanser:q8_usb", "malformed"), ("quanser:aero@0?gain=x", "gain"),
                         ("quanser:aero@0?signs=2,1", "signs"),
                         ("quanser:aero@0?map=none.toml", "none.toml")):
        with pytest.raises(RigError, match=culprit):
            open_rig(uri)


def test_closed_loop_through_quanser_equals_sim_on_the_same_encoders(board) -> None:
    # AERO: rest pose 0, so the board's count grid is the twin's: the same run bit for bit
    direct = _run(open_rig("quanser:aero@0"), QUANSER_MAPS["aero"].preset)
    sim = _run(_sim_like("aero"), QUANSER_MAPS["aero"].preset)
    n = direct.steps
    assert not direct.stopped_early and n == sim.steps
    assert np.array_equal(direct.log.state_measured[:n], sim.log.state_measured[:n])
    assert np.allclose(direct.log.u_sent[:n], sim.log.u_sent[:n], atol=1e-6)
    # the board really drove the twin: its applied volts are the commands sent
    volts = np.array([h[1:] for h in board.BOARDS[-1].history])
    assert np.allclose(volts[:n - 1], direct.log.u_sent[:n - 1])


def test_closed_loop_on_the_heli_stays_within_encoder_quantisation(board) -> None:
    # the heli is zeroed on its stop at -40.5 deg: its grid is offset from the twin's, so the
    # two runs differ, by about the encoder quantum
    direct = _run(open_rig("quanser:heli@q8_usb:0"), "quanser-heli")
    sim = _run(_sim_like("heli"), "quanser-heli")
    n = direct.steps
    assert not direct.stopped_early and n == sim.steps
    q = np.array(QUANSER_MAPS["heli"].quanta)
    diff = np.abs(direct.log.state_measured[:n, :2] - sim.log.state_measured[:n, :2]).max(0)
    assert np.all(diff <= 2.5 * q), (diff / q)   # measured: 1.2 and 2.0 quanta
    assert np.abs(direct.log.state_measured[0, 0] - math.radians(-40.5)) < q[0]


def _ends_safe(board, result, words: str) -> None:
    b = board.BOARDS[-1]
    assert result.stopped_early and words in result.stop_reason, result.stop_reason
    assert np.all(b.motor_volts() == 0.0)
    assert b.closed


def test_stalled_host_board_watchdog_zeroes_within_one_period(board) -> None:
    board.configure(faults=["stall:0.3@1.0"])
    rig = open_rig("quanser:heli@q8_usb:0")
    result = _run(rig, "quanser-heli")
    b = board.BOARDS[-1]
    _ends_safe(board, result, "watchdog expired")
    assert rig.rig.stop_reason is not None and "host stalled" in rig.rig.stop_reason
    assert b.expired_at is not None
    assert b.expired_at - b.last_reload <= rig.rig.watchdog_s + 1e-9
    hist = np.array(b.history)
    live = hist[hist[:, 0] <= b.last_reload]
    assert np.any(live[-1, 1:] != 0.0)          # motors were driven up to the stall
    after = hist[hist[:, 0] > b.last_reload + rig.rig.watchdog_s + b.period + 1e-9]
    assert len(after) and np.all(after[:, 1:] == 0.0)   # zero within one watchdog period


def test_board_that_fails_to_open_is_named_and_drives_nothing(board) -> None:
    board.configure(faults=["open-fail"])
    rig = open_rig("quanser:aero@0")
    with pytest.raises(LinkLost, match=r"quanser:aero@0.*did not open"):
        rig.open()
    assert board.BOARDS == []


def test_garbage_encoder_stops_with_zeroed_outputs(board) -> None:
    board.configure(faults=["garbage@0.5"])
    rig = open_rig("quanser:aero@0")
    result = _run(rig, QUANSER_MAPS["aero"].preset)
    _ends_safe(board, result, "implausible encoder")
    assert 0.45 < result.steps * rig.period < 0.55
    assert board.BOARDS[-1].led == (1.0, 0.0, 0.0)      # the LED shows the fault


@pytest.mark.parametrize("uri", ["quanser:aero@0", "quanser:heli@q8_usb:0"])
def test_write_error_mid_run_stops_with_zeroed_outputs(board, uri: str) -> None:
    board.configure(faults=["write-error@0.5"])
    rig = open_rig(uri)
    result = _run(rig, rig.params.name)
    _ends_safe(board, result, "writing the motor voltages failed")
    assert rig.rig.stop_reason.startswith("writing the motor voltages failed")


def test_arm_sets_the_board_watchdog_and_the_enables(board) -> None:
    rig = open_rig("quanser:aero@0")
    rig.open()
    b = board.BOARDS[-1]
    assert b.led == (0.0, 1.0, 0.0) and b.watchdog_timeout is None
    rig.arm()
    assert b.watchdog_timeout == pytest.approx(0.1)
    assert b.analog_expiry == {0: 0.0, 1: 0.0} and b.digital_expiry == {0: 0, 1: 0}
    assert list(b.digital[:2]) == [1, 1] and b.led == (1.0, 0.5, 0.0)
    rig.read()
    rig.write(np.array([3.0, -2.0]))
    s = rig.read()
    spin = b.twin.rotor_speed
    expect = board.K_OMEGA * np.array([3.0, -2.0]) if spin is None else spin
    assert np.allclose(s.rotor_speed, expect) and np.allclose(rig.rig.rotor_speed, expect)
    assert np.allclose(s.tau, [3.0, -2.0])
    rig.close()
    assert list(b.digital[:2]) == [0, 0] and b.watchdog_timeout is None and b.closed


def _cli(args: list[str], env_extra: dict[str, str] | None = None,
         cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(FAKE), str(Path(__file__).parents[1]),
                                         env.get("PYTHONPATH", "")])
    env.pop("HELI2DOF_FAKE_QUANSER", None)
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "twin.cli.main", *args], env=env,
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def test_simulate_cli_on_the_fake_board_equals_sim_and_stops_on_a_stall(tmp_path: Path) -> None:
    qmap = QUANSER_MAPS["aero"]
    p = resolve_params(qmap.preset).replace(
        name="aero-encoders", encoder_counts_pitch=qmap.counts_per_rev[0],
        encoder_counts_yaw=qmap.counts_per_rev[1])
    p.save(tmp_path / "aero-encoders.toml")
    common = ["simulate", "--params", qmap.preset, "--controller", "lqr", "--duration", "2",
              "--no-rrd", "--quiet"]
    out = {}
    for name, rig in (("quanser", "quanser:aero@0"),
                      ("sim", f"sim:{tmp_path / 'aero-encoders.toml'}")):
        done = _cli([*common, "--rig", rig, "--summary", str(tmp_path / f"{name}.json")])
        assert done.returncode in (0, 1) and "Traceback" not in done.stderr, done.stderr
        out[name] = json.loads((tmp_path / f"{name}.json").read_text())
        out[name]["status"] = done.returncode   # 1 if the run breached the paper's k_a
    assert out["quanser"]["status"] == out["sim"]["status"]
    assert out["quanser"]["stop_reason"] == out["sim"]["stop_reason"] == "completed"
    # the same run; the summary's errors use the true angles where the rig knows them
    # (sim:) and the encoders' where it does not (a board): they differ by the quantum
    q = min(qmap.quanta)
    assert out["quanser"]["steps"] == out["sim"]["steps"]
    assert out["quanser"]["max_abs_u_d"] == pytest.approx(out["sim"]["max_abs_u_d"], rel=1e-6)
    for key in ("rms_error_rad", "max_abs_error_rad"):
        assert out["quanser"][key] == pytest.approx(out["sim"][key], abs=q), key
    # the paper scenario as `heli2dof simulate` runs it by default, on both rigs: the same
    # run, ending (ANNIBOCC on the paper's nominal breaches the AERO) at the same step
    paper = {}
    for name, rig in (("quanser", "quanser:aero@0"), ("sim", f"sim:{qmap.preset}")):
        done = _cli(["simulate", "--rig", rig, "--duration", "3", "--no-rrd", "--quiet",
                     "--summary", str(tmp_path / f"paper-{name}.json")])
        assert done.returncode in (0, 1) and "Traceback" not in done.stderr, done.stderr
        paper[name] = json.loads((tmp_path / f"paper-{name}.json").read_text())
    for key in ("steps", "stop_reason", "outcome"):
        assert paper["quanser"].get(key) == paper["sim"].get(key), key
    stalled = _cli([*common, "--rig", "quanser:aero@0"],
                   {"HELI2DOF_FAKE_QUANSER": json.dumps({"faults": ["stall:0.5@1.0"]})})
    assert stalled.returncode == 1, stalled.stderr
    assert "watchdog expired" in stalled.stdout and "Traceback" not in stalled.stderr


@pytest.mark.slow
def test_recordings_through_quanser_calibrate_and_validate(board, tmp_path: Path) -> None:
    """docs/quanser.md's recipe on the fake board: an identification run with yaw clamped
    (by hand on a rig, by the fake here), calibrate, then validate a closed-loop run."""
    from twin.cli.main import main

    board.configure(lock="yaw")
    pitch = tmp_path / "pitch.rrd"
    assert main(["simulate", "--rig", "quanser:heli@q8_usb:0", "--params", "quanser-heli",
                 "--lock", "yaw", "--controller", "excitation", "--excitation", "prbs",
                 "--amplitude", "6", "0", "--offset", "8", "0", "--duration", "2.5",
                 "--rrd", str(pitch), "--quiet"]) == 0
    summary = tmp_path / "cal.json"
    assert main(["calibrate", str(pitch), "--params", "quanser-heli", "--fit", "Dp",
                 "--out", str(tmp_path / "fit.toml"), "--summary", str(summary),
                 "--starts", "1", "--quiet"]) == 0
    fit = json.loads(summary.read_text())
    assert fit["parameters"]["Dp"]["value"] == pytest.approx(0.8, rel=0.02)
    board.configure()
    run = tmp_path / "lqr.rrd"
    main(["simulate", "--rig", "quanser:aero@0", "--params", QUANSER_MAPS["aero"].preset,
          "--controller", "lqr", "--duration", "3", "--rrd", str(run), "--quiet"])
    val = tmp_path / "val.json"
    assert main(["validate", str(run), "--params", QUANSER_MAPS["aero"].preset,
                 "--controller", "lqr", "--summary", str(val)]) == 0
    axes = json.loads(val.read_text())["axes"]   # the twin of the board's plant: a 100 % fit
    assert axes["pitch"]["angle_fit_pct"] > 99.9 and axes["yaw"]["angle_fit_pct"] > 99.9
