"""Reading real rigs' logs: time that starts late and jitters, a zero-voltage pre-roll, an
angle in degrees or with the other sign, extra columns, a byte-order mark; and the column
map's units, signs and offsets (``ROLE=[-]COLUMN[:UNIT][@OFFSET]``)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.calibration.logs import Column, LogError, parse_columns, read_log
from twin.cli.main import main as heli2dof
from twin.plant.params import PRESETS

TOOL = Path(__file__).resolve().parent.parent / "tools" / "aero_step_csv.py"


def _aero(path: Path, *flags: str) -> Path:
    subprocess.run([sys.executable, str(TOOL), str(path), "--duration", "3", "--pre-roll",
                    "0.5", *flags], check=True, capture_output=True, timeout=120)
    return path


@pytest.mark.parametrize("text, name, factor", [
    ("pitch_angle", "pitch_angle", 1.0),
    ("pitch_angle:deg", "pitch_angle", math.pi / 180),
    ("-pitch_angle:deg", "pitch_angle", -math.pi / 180),
    ("-pitch_angle", "pitch_angle", -1.0),
    ("pitch_angle:rad", "pitch_angle", 1.0),
    ("data:2:deg", "data:2", math.pi / 180),      # a MAT row keeps its VAR:ROW
    ("data:2", "data:2", 1.0),
])
def test_column_sign_and_unit(text, name, factor) -> None:
    c = Column.parse("theta", text)
    assert c.name == name and c.factor == pytest.approx(factor)


def test_a_column_offset_shifts_the_frame_and_keeps_the_quantum(tmp_path) -> None:
    """``theta=pitch_angle@OFFSET`` (rad, after sign and unit): a log zeroed far from level
    read in a parameter file's frame; the encoder's grid is still seen."""
    assert Column.parse("theta", "-pitch_angle:deg@-1.5") == Column(
        "pitch_angle", -math.pi / 180, "deg", -1.5)
    assert parse_columns("time=t,theta=a@0.25") == {"time": "t", "theta": "a@0.25"}
    with pytest.raises(LogError, match="offset 'x' of theta is not a number"):
        parse_columns("time=t,theta=a@x")
    with pytest.raises(LogError, match="offset 'inf' of theta is not finite"):
        parse_columns("time=t,theta=a@inf")
    path = _aero(tmp_path / "si.csv", "--encoder-zero", "level")
    cols = "time=time,Vp=pitch_voltage,theta=pitch_angle"
    plain = read_log(path, PRESETS["paper"], columns=parse_columns(cols), lock="yaw")
    shifted = read_log(path, PRESETS["paper"], columns=parse_columns(cols + "@-0.125"),
                       lock="yaw")
    assert np.array_equal(shifted.y[:, 0], plain.y[:, 0] - 0.125)
    assert plain.quantum[0] > 0.0
    assert shifted.quantum[0] == pytest.approx(plain.quantum[0], rel=1e-9)


def test_an_offset_written_in_degrees_is_blamed_not_the_unit(tmp_path) -> None:
    """``theta=pitch_angle:deg@-62.7``: the column and its unit are right, the offset is in
    degrees where it must be in rad. The error names the offset and its value in rad
    (before, it said "reaches 62.7 rad in the declared unit: check the unit")."""
    path = tmp_path / "deg.csv"
    time_s = np.arange(0.0, 5.0, 0.002)
    theta_deg = 62.7 + 5.0 * np.sin(time_s)          # zeroed at the rest, -62.7 deg
    np.savetxt(path, np.c_[time_s, np.zeros_like(time_s), theta_deg], delimiter=",",
               comments="", header="time,pitch_voltage,pitch_angle")
    cols = "time=time,Vp=pitch_voltage,theta=pitch_angle:deg"
    with pytest.raises(LogError) as exc:
        read_log(path, PRESETS["paper"], columns=parse_columns(cols + "@-62.7"), lock="yaw")
    msg = str(exc.value)
    assert "the offset @-62.7 of theta" in msg and "OFFSET is in SI (rad)" in msg, msg
    assert "write @-1.09432" in msg and "check the unit" not in msg, msg
    ok = read_log(path, PRESETS["paper"], columns=parse_columns(cols + "@-1.09432"),
                  lock="yaw")
    assert abs(float(np.max(np.abs(ok.y[:, 0])))) < 0.1
    # an offset that is not the mistake (the column itself out of range) keeps the unit's
    with pytest.raises(LogError, match="check the unit and the column"):
        read_log(path, PRESETS["paper"], columns=parse_columns(
            "time=time,Vp=pitch_voltage,theta=pitch_angle:rad@0.5"), lock="yaw")


def test_a_declared_yaw_with_an_offset_may_turn_any_number_of_times(tmp_path) -> None:
    """A slip ring's yaw: ``psi=yaw_angle:rad@OFFSET`` past five turns is read, as a declared
    yaw column is (validate's yaw reference too, eb05d9c); undeclared, the offset that
    carries it past five turns is still named (the old code refused the declared one)."""
    path = tmp_path / "turns.csv"
    time_s = np.arange(0.0, 5.0, 0.002)
    psi = 6.0 * time_s                                 # 0 -> 30 rad, inside five turns
    np.savetxt(path, np.c_[time_s, np.zeros_like(time_s), np.zeros_like(time_s), psi],
               delimiter=",", comments="", header="time,yaw_voltage,pitch_angle,yaw_angle")
    cols = "time=time,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle"
    log = read_log(path, PRESETS["paper"], columns=parse_columns(cols + ":rad@3.0"),
                   lock="pitch")
    assert np.array_equal(log.y[:, 1], psi + 3.0)
    with pytest.raises(LogError, match="the offset @3 of psi"):
        read_log(path, PRESETS["paper"], columns=parse_columns(cols + "@3.0"), lock="pitch")


def test_a_unit_that_does_not_fit_the_role_is_refused() -> None:
    with pytest.raises(LogError, match="unit 'deg' does not apply to time"):
        parse_columns("time=t:deg,theta=a")
    with pytest.raises(LogError, match="unit 'furlong' does not apply to theta"):
        parse_columns("time=t,theta=a:furlong")
    assert Column.parse("time", "t:ms").factor == pytest.approx(1e-3)


def test_a_real_looking_aero_export_reads_as_its_si_twin(tmp_path) -> None:
    """Late start, jitter, degrees, flipped sign, extra columns: the same log in SI."""
    plain = read_log(_aero(tmp_path / "si.csv", "--encoder-zero", "level"), PRESETS["paper"],
                     columns=parse_columns("time=time,Vp=pitch_voltage,theta=pitch_angle"),
                     lock="yaw")
    messy = _aero(tmp_path / "messy.csv", "--encoder-zero", "level", "--t0", "812.25",
                  "--time-jitter", "3e-6", "--degrees", "--flip", "--extra-columns")
    raw = messy.read_bytes()
    messy.write_bytes(b"\xef\xbb\xbf" + raw)                         # Excel's byte-order mark
    lg = read_log(messy, PRESETS["paper"], lock="yaw", columns=parse_columns(
        "time=time,Vp=pitch_voltage,theta=-pitch_angle:deg"))
    assert lg.n == plain.n and lg.t[0] == 0.0
    assert lg.period == pytest.approx(plain.period, rel=1e-6)
    assert np.max(np.abs(lg.y[:, 0] - plain.y[:, 0])) < 1e-6
    assert lg.quantum[0] == pytest.approx(2 * math.pi / 2048, rel=1e-6)   # seen in degrees
    assert np.all(lg.u[: int(0.5 / lg.period) - 1, 0] == 0.0)            # the pre-roll
    assert plain.y[0, 0] < -0.05                                          # hanging, not level


def test_degrees_without_a_unit_name_the_fix(tmp_path, capsys) -> None:
    path = _aero(tmp_path / "deg.csv", "--degrees", "--encoder-zero", "level")
    rc = heli2dof(["calibrate", str(path), "--params", "paper", "--lock", "yaw",
                   "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle",
                   "--out", str(tmp_path / "x.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "deg.csv" in err and "'pitch_angle'" in err
    assert "theta=COLUMN:deg" in err and "Traceback" not in err


def test_a_flipped_angle_is_pointed_out(tmp_path) -> None:
    from twin.calibration.logs import sign_hint

    path = _aero(tmp_path / "flipped.csv", "--flip")
    base = PRESETS["paper"]
    flipped = read_log(path, base, lock="yaw", columns=parse_columns(
        "time=time,Vp=pitch_voltage,theta=pitch_angle"))
    hint = sign_hint(flipped, base)
    assert hint is not None and "flipped.csv" in hint and "theta=-COLUMN" in hint
    fixed = read_log(path, base, lock="yaw", columns=parse_columns(
        "time=time,Vp=pitch_voltage,theta=-pitch_angle"))
    assert sign_hint(fixed, base) is None


def test_a_declared_yaw_may_turn_more_than_five_times(tmp_path) -> None:
    """A slip ring's yaw (the AERO's) may turn many times in a 35 s log: declared in rad it
    is read at any value (before: "in the declared unit, beyond 31.42 rad: check the unit");
    undeclared, the error offers the declaration. The pitch keeps its stop check."""
    path = tmp_path / "turns.csv"
    time_s = np.arange(0.0, 5.0, 0.002)
    psi = -8.0 * time_s                         # to -40 rad: six turns
    np.savetxt(path, np.c_[time_s, np.zeros_like(time_s), np.zeros_like(time_s), psi],
               delimiter=",", comments="", header="time,yaw_voltage,pitch_angle,yaw_angle")
    cols = "time=time,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle"
    with pytest.raises(LogError, match="declare it, --columns psi=COLUMN:rad"):
        read_log(path, PRESETS["paper"], columns=parse_columns(cols))
    lg = read_log(path, PRESETS["paper"], columns=parse_columns(cols + ":rad"))
    assert lg.y[-1, 1] == pytest.approx(psi[-1])
    with pytest.raises(LogError, match="in the declared unit"):
        read_log(path, PRESETS["paper"], columns=parse_columns(
            "time=time,Vy=yaw_voltage,theta=yaw_angle:rad,psi=pitch_angle:rad"))


def test_a_rotor_speed_in_rpm_is_refused_unless_declared(tmp_path) -> None:
    """An AERO 2 export's tachometer in rpm was read as rad/s without a word (unit D's 4 V
    log: motor speed fit -1914.6 %, and in a fit the wrong speed enters the residual)."""
    path = tmp_path / "rpm.csv"
    time_s = np.arange(0.0, 5.0, 0.002)
    rad_s = 108.0 * (1.0 - np.exp(-time_s / 0.17))          # unit D's 8 V step speed
    np.savetxt(path, np.c_[time_s, np.full_like(time_s, 8.0), 0.1 * rad_s / 108.0,
                           rad_s * 60.0 / (2.0 * math.pi), rad_s],
               delimiter=",", comments="", header="time,Vp,pitch,speed_rpm,speed_rad_s")
    base = PRESETS["quanser-aero2"]
    cols = "time=time,Vp=Vp,theta=pitch"
    with pytest.raises(LogError, match=r"looks like rpm; declare the unit \(--columns "
                                       r"wp=COLUMN:rpm\)"):
        read_log(path, base, columns=parse_columns(cols + ",wp=speed_rpm"), lock="yaw")
    lg = read_log(path, base, columns=parse_columns(cols + ",wp=speed_rpm:rpm"), lock="yaw")
    ok = read_log(path, base, columns=parse_columns(cols + ",wp=speed_rad_s"), lock="yaw")
    assert lg.w[:, 0] == pytest.approx(ok.w[:, 0])


def test_a_row_of_units_under_the_header_is_named(tmp_path) -> None:
    """Lab exports put units under the header ('s,V,deg'): the error said only that 's' is
    not a number."""
    path = tmp_path / "units.csv"
    rows = "\n".join(f"{k * 0.002:.3f},0,{0.01 * math.sin(k * 0.002):.6f}" for k in range(2500))
    path.write_text("t,Vp,pitch\ns,V,deg\n" + rows + "\n")
    with pytest.raises(LogError, match="row 2 looks like a row of units: delete it"):
        read_log(path, PRESETS["paper"], columns=parse_columns("time=t,Vp=Vp,theta=pitch:deg"))


def test_a_log_of_one_axis_with_no_lock_asks_whether_the_other_was_locked(tmp_path) -> None:
    # unit D's pitch step scored without --lock yaw: the twin's yaw turned and the score
    # fell far below the locked one, with no word why
    from twin.calibration.logs import lock_hint

    path = _aero(tmp_path / "step.csv")
    base = PRESETS["paper"]
    cols = parse_columns("time=time,Vp=pitch_voltage,theta=pitch_angle")
    free = read_log(path, base, columns=cols)
    hint = lock_hint(free)
    assert hint is not None and "step.csv" in hint and "--lock yaw" in hint
    assert lock_hint(read_log(path, base, columns=cols, lock="yaw")) is None


def test_calibrate_says_so_in_a_score_too(tmp_path, capsys) -> None:
    from twin.cli.main import main

    path = _aero(tmp_path / "step.csv")
    rc = main(["calibrate", str(path), "--params", "paper", "--score-only",
               "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle"])
    err = capsys.readouterr().err
    assert rc == 0 and "no axis is locked" in err and "--lock yaw" in err
    main(["calibrate", str(path), "--params", "paper", "--score-only", "--lock", "yaw",
          "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle"])
    assert "no axis is locked" not in capsys.readouterr().err
