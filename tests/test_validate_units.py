"""validate's reference columns take the angles' units and frame shift, and refuse degrees
read as radians (a judge's closed-loop log in degrees; issue 19's outside check)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from twin.cli.main import main
from twin.recording.replay import load_recording

NAMES = ("time", "Vp", "Vy", "pitch", "yaw", "pitch_ref", "yaw_ref")


@pytest.fixture(scope="module")
def pid_table(tmp_path_factory):
    """A 3 s PID run of quanser-heli, as a table: time, voltages, angles and references."""
    tmp = tmp_path_factory.mktemp("pidu")
    rrd = tmp / "pid.rrd"
    assert main(["simulate", "--controller", "pid", "--params", "quanser-heli",
                 "--reference", "paper", "--duration", "3", "--rrd", str(rrd),
                 "--quiet"]) in (0, 1)
    rec = load_recording(rrd)
    return np.column_stack([rec.time_s, rec.pair("/input/{ax}:u_sent"),
                            rec.pair("/tracking/{ax}:measured"),
                            rec.pair("/tracking/{ax}:y_d")])


def _write(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(NAMES)
        w.writerows(rows.tolist())
    return path


def _validate(path, cols, out):
    return main(["validate", str(path), "--params", "quanser-heli", "--controller", "pid",
                 "--columns", cols, "--summary", str(out)])


def test_references_in_degrees_are_declared_or_refused(pid_table, tmp_path, capsys):
    deg = pid_table.copy()
    deg[:, 3:7] = np.degrees(deg[:, 3:7])
    table = _write(tmp_path / "deg.csv", deg)
    out = tmp_path / "v.json"
    angles = "time=time,Vp=Vp,Vy=Vy,theta=pitch:deg,psi=yaw:deg"
    assert _validate(table, angles + ",pitch_ref=pitch_ref:deg,yaw_ref=yaw_ref:deg", out) == 0
    s = json.loads(out.read_text())
    assert min(s["axes"][ax]["angle_fit_pct"] for ax in ("pitch", "yaw")) > 99.9
    capsys.readouterr()
    # the references left in degrees, undeclared: refused, naming what to pass
    assert _validate(table, angles + ",pitch_ref=pitch_ref,yaw_ref=yaw_ref", out) == 2
    err = capsys.readouterr().err
    assert "'pitch_ref'" in err and "looks like degrees" in err
    assert "pitch_ref=COLUMN:deg" in err


def test_a_reference_takes_the_angles_frame_shift(pid_table, tmp_path):
    shift = 0.1
    moved = pid_table.copy()
    moved[:, [3, 5]] += shift          # the log's pitch zero 0.1 rad below the twin's
    table = _write(tmp_path / "moved.csv", moved)
    out = tmp_path / "v.json"
    cols = (f"time=time,Vp=Vp,Vy=Vy,theta=pitch@{-shift},psi=yaw,"
            f"pitch_ref=pitch_ref@{-shift},yaw_ref=yaw_ref")
    assert _validate(table, cols, out) == 0
    s = json.loads(out.read_text())
    assert s["axes"]["pitch"]["angle_fit_pct"] > 99.9, s["axes"]["pitch"]
    assert math.isfinite(s["axes"]["yaw"]["angle_fit_pct"])


def test_a_declared_yaw_reference_of_many_turns_is_taken_as_calibrate_takes_the_yaw(
        pid_table, tmp_path, capsys):
    """A rig on a slip ring: yaw and its reference seven turns from the twin's zero. calibrate
    takes a declared yaw at any value; validate refused the declared reference beyond five
    turns ("check the unit"). Declared, both are taken; undeclared, both are still refused
    as degrees, the reference with the declaration that takes it."""
    turned = pid_table.copy()
    turned[:, [4, 6]] += 7 * 2 * math.pi
    table = _write(tmp_path / "turned.csv", turned)
    out = tmp_path / "v.json"
    base = "time=time,Vp=Vp,Vy=Vy,theta=pitch,pitch_ref=pitch_ref,"
    assert _validate(table, base + "psi=yaw:rad,yaw_ref=yaw_ref:rad", out) == 0
    s = json.loads(out.read_text())
    assert min(s["axes"][ax]["angle_fit_pct"] for ax in ("pitch", "yaw")) > 99.9, s["axes"]
    capsys.readouterr()
    assert _validate(table, base + "psi=yaw:rad,yaw_ref=yaw_ref", out) == 2
    err = capsys.readouterr().err
    assert "'yaw_ref'" in err and "yaw_ref=COLUMN:rad" in err
