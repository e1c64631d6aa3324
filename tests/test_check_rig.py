"""``heli2dof check-rig``: on sim: it reports a correct rig; on a miswired fake board it finds
the reversed encoder or motor and writes a mapping file that makes the rig right."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from controllers import make_reference
from controllers.registry import controller_entry
from twin.cli.main import main
from twin.hal import open_rig
from twin.hal.quanser_maps import load_map
from twin.plant.params import resolve_params
from twin.run.loop import run_closed_loop


def _report(path: Path) -> dict:
    data = json.loads(path.read_text())
    data["by_name"] = {c["check"]: c for c in data["checks"]}
    return data


@pytest.mark.parametrize("preset", ["quanser-heli", "quanser-aero"])
def test_check_rig_on_sim_reports_what_a_correct_rig_reports(tmp_path: Path, capsys,
                                                             preset: str) -> None:
    code = main(["check-rig", f"sim:{preset}", "--yes", "--yaw-turn",
                 "--report", str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    assert code == 0, out
    r = _report(tmp_path / "r.json")
    assert r["passed"] and r["rest"]["still"]
    assert r["rest"]["pitch_rad"] == pytest.approx(resolve_params(preset).rest_pitch, abs=2e-3)
    assert r["pulses"]["pitch"]["peak_pitch_rad"] > 0 and r["pulses"]["yaw"]["peak_yaw_rad"] > 0
    assert "yaw turn skipped" in out and "no mapping file" in out
    if resolve_params(preset).tachometers:   # the AERO's rotors: forward, ~17 rad/s per V
        assert 10.0 < r["pulses"]["pitch"]["rotor_rad_s_per_v"] < 30.0


def test_check_rig_finds_a_reversed_encoder_and_its_map_fixes_the_rig(board, tmp_path) -> None:
    # the hand turn from 4 to 6 s of board time, inside the 5 s wait (counted in the rig's
    # samples from about 2.7 s: not in how fast a loaded machine reads the fake board)
    board.configure(encoder_signs=[-1, 1], faults=["yaw-turn:2@4"])
    out = tmp_path / "rig-map.toml"
    code = main(["check-rig", "quanser:heli@q8_usb:0", "--yes", "--yaw-turn", "--turn-s", "5",
                 "--map-out", str(out), "--report", str(tmp_path / "r.json")])
    assert code == 1
    r = _report(tmp_path / "r.json")
    assert not r["by_name"]["pitch direction matches quanser-heli"]["ok"]
    assert r["by_name"]["yaw direction matches quanser-heli"]["ok"]
    assert r["by_name"]["yaw counts per revolution"]["ok"]     # 8192 confirmed by hand
    assert r["map_changes"] == {"encoder_signs": {"pitch": -1}}
    assert load_map(out).encoder_signs == (-1, 1)
    # the miswired rig through its map flies the closed loop like a correct one
    p = resolve_params("quanser-heli")
    logs = []
    for uri, wiring in ((f"quanser:heli@q8_usb:0?map={out}", [-1, 1]),
                        ("quanser:heli@q8_usb:0", [1, 1])):
        board.configure(encoder_signs=wiring)
        ctl = controller_entry("lqr").build(p.model(), p.control_period,
                                            rng=np.random.default_rng(0))
        result = run_closed_loop(ctl, open_rig(uri), make_reference("paper"), 2.0)
        assert not result.stopped_early, result.stop_reason
        logs.append(result.log)
    assert np.array_equal(logs[0].state_measured[:logs[0].n], logs[1].state_measured[:logs[1].n])


def test_check_rig_reads_a_reversed_motor_from_its_tachometer(board, tmp_path) -> None:
    # the AERO board on a beam resting on its stop: a reversed main motor pushes into it
    board.configure(voltage_signs=[-1, 1], start=[math.radians(-40.5), 0.0, 0.0, 0.0])
    out = tmp_path / "rig-map.toml"
    code = main(["check-rig", "quanser:aero@0", "--yes", "--map-out", str(out),
                 "--report", str(tmp_path / "r.json")])
    assert code == 1
    r = _report(tmp_path / "r.json")
    assert not r["by_name"]["pitch tachometer sign"]["ok"]
    assert r["pulses"]["pitch"]["rotor_rad_s_per_v"] < -1.0    # backwards, in rad/s per V
    assert r["by_name"]["yaw tachometer sign"]["ok"]
    assert r["map_changes"]["voltage_signs"] == {"pitch": -1}
    assert load_map(out).voltage_signs == (-1, 1)


def test_check_rig_without_a_terminal_needs_yes(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(sys, "stdin", open("/dev/null"))
    code = main(["check-rig", "sim:quanser-heli"])
    err = capsys.readouterr().err
    assert code == 2 and "--yes" in err.splitlines()[-1]


def _wait_at_rest(uri: str, preset: str, timeout: float = 60.0) -> None:
    """Read the rig disarmed until it rests on its stop."""
    rig = open_rig(uri, params=preset)
    rig.open()
    try:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            s = rig.read()
            if abs(s.state[0] - resolve_params(preset).rest_pitch) < 1e-3 \
                    and np.all(np.abs(s.state[2:]) < 1e-3):
                return
        raise AssertionError(f"the served twin did not come to rest: {s.state}")
    finally:
        rig.close()


@pytest.mark.network
def test_check_rig_over_mavlink_reports_the_served_twin_correct(tmp_path: Path, capsys) -> None:
    # the bring-up reads the encoders disarmed (the host asks the rig for its state), then
    # pulses each motor, over real loopback sockets against `heli2dof rig` in real time
    from twin.hal.loopback import serve_in_process

    # (the rig's watchdog relaxed: a host starved of CPU on a loaded machine is not what
    # this tests)
    with serve_in_process("--params", "quanser-heli", "--watchdog-ms", "2000") as served:
        _wait_at_rest(served.uri, "quanser-heli")   # the served twin starts level
        code = main(["check-rig", served.uri, "--params", "quanser-heli", "--yes",
                     "--report", str(tmp_path / "r.json")])
    cap = capsys.readouterr()
    # on failure, the cause: what check-rig said, its report, and the rig's own stderr
    # (a watchdog trip, a refused host, a traceback)
    report = tmp_path / "r.json"
    why = (f"check-rig exit {code}\nstdout:\n{cap.out}\nstderr:\n{cap.err}\nreport: "
           f"{report.read_text() if report.exists() else None}\n"
           f"rig stderr:\n{served.stderr_tail}")
    assert code == 0, why
    r = _report(report)
    assert r["passed"] and r["rest"]["still"], why
    assert r["rest"]["pitch_rad"] == pytest.approx(resolve_params("quanser-heli").rest_pitch,
                                                   abs=5e-3)
    assert r["pulses"]["pitch"]["peak_pitch_rad"] > 0, why
    assert r["pulses"]["yaw"]["peak_yaw_rad"] > 0, why


@pytest.mark.network
def test_check_rig_over_mavlink_names_a_profile_mismatch(capsys) -> None:
    from twin.hal.loopback import serve_in_process

    with serve_in_process("--params", "quanser-heli", "--lockstep") as served:
        code = main(["check-rig", served.uri, "--yes"])   # --params left at paper
    err = capsys.readouterr().err.splitlines()[-1]
    assert code == 2 and "does not match --params paper" in err and "H2D_FS_P" in err


def _served_rig_thread(preset: str):
    """A free-running RigServer on a loopback port, served on a thread: (server, stop, t)."""
    import threading

    from twin.hal.mavlink.server import RigServer

    server = RigServer("udpin:127.0.0.1:0", preset)
    stop = threading.Event()
    t = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    t.start()
    assert server.ready.wait(30.0)
    return server, stop, t


@pytest.mark.network
@pytest.mark.parametrize("volts, why", [(["nan", "1"], "must be finite"),
                                        (["500", "1"], "beyond the pitch motor's limit"),
                                        (["1", "-15.5"], "beyond the yaw motor's limit")])
def test_check_rig_refuses_a_pulse_it_cannot_apply_before_sending_anything(
        capsys, volts: list[str], why: str) -> None:
    # a NaN pulse was refused only after the rig had been opened and armed; a 500 V pulse
    # on a +-24 / +-15 V rig was applied clamped and reported as "+500.0 V": both are
    # refused now before a single datagram reaches the rig (real loopback sockets)
    server, stop, t = _served_rig_thread("quanser-heli")
    try:
        port = server.address[1]
        try:
            code = main(["check-rig", f"udpout:127.0.0.1:{port}", "--params", "quanser-heli",
                         "--volts", *volts, "--yes", "--rest-s", "0.05"])
        except SystemExit as exc:   # a usage error at parse (argparse exits)
            code = exc.code
        time.sleep(0.2)   # anything sent would have arrived by now
        received = server.conn.stats.rx_packets
    finally:
        stop.set()
        t.join(10.0)
        server.close()
    cap = capsys.readouterr()
    assert code == 2, cap
    assert why in cap.err, cap.err
    assert received == 0 and server.stats.owner_commands == 0 and not server.stats.stops
    assert "Open " not in cap.out   # refused before the first question


def test_check_rig_accepts_a_pulse_within_the_limits_and_reports_it(tmp_path: Path) -> None:
    code = main(["check-rig", "sim:quanser-heli", "--yes", "--volts", "12", "3",
                 "--report", str(tmp_path / "r.json")])
    r = _report(tmp_path / "r.json")
    assert code == 0
    assert r["pulses"]["pitch"]["volts"] == 12.0 and r["pulses"]["yaw"]["volts"] == 3.0
