"""An empty CSV log, or one with a header line only, given to calibrate or validate
without --columns: the error says the log holds no data and names the file (before, it
said "--columns must map 'time'", sending the user after a mapping problem that is not
there, the header having a ``time`` column)."""

from __future__ import annotations

import pytest
from _support import cli_error

HEADER = "time,pitch_voltage,pitch_angle\n"


@pytest.mark.parametrize("command", ["calibrate", "validate"])
@pytest.mark.parametrize("text, said", [("", "empty file"), (HEADER, "no data after the header"),
                                        (HEADER + "\n \n", "no data after the header")])
def test_an_empty_log_says_it_is_empty(tmp_path, capsys, command, text, said):
    log = tmp_path / "run.csv"
    log.write_text(text)
    extra = (["--out", str(tmp_path / "fit.toml")] if command == "calibrate"
             else ["--controller", "pid"])
    extra += ["--params", "quanser-heli"]
    line = cli_error([command, str(log), *extra], capsys)
    assert said in line and str(log) in line, line
    assert "--columns must map" not in line, line


def test_a_header_only_log_with_columns_says_it_is_empty(tmp_path, capsys):
    log = tmp_path / "run.csv"
    log.write_text(HEADER)
    line = cli_error(["calibrate", str(log), "--out", str(tmp_path / "fit.toml"), "--params",
                      "quanser-heli", "--columns",
                      "time=time,Vp=pitch_voltage,theta=pitch_angle"], capsys)
    assert "no data after the header" in line and "time, pitch_voltage" in line, line


def test_a_log_with_rows_but_no_columns_still_asks_for_the_map(tmp_path, capsys):
    log = tmp_path / "run.csv"
    log.write_text(HEADER + "0,0,0\n0.01,0,0\n")
    line = cli_error(["calibrate", str(log), "--out", str(tmp_path / "fit.toml"),
                      "--params", "quanser-heli"], capsys)
    assert "--columns must map 'time'" in line, line


@pytest.mark.parametrize("name, said", [("run.mat", "not a readable MATLAB file"),
                                        ("run.csv.gz", "empty file")])
def test_an_empty_mat_or_gzip_log_says_so(tmp_path, capsys, name, said):
    log = tmp_path / name
    log.write_bytes(b"")
    line = cli_error(["calibrate", str(log), "--out", str(tmp_path / "fit.toml"), "--params",
                      "quanser-heli"], capsys)
    assert said in line and str(log) in line and "--columns must map" not in line, line


def test_an_empty_mat_log_with_columns_is_no_internal_error(tmp_path, capsys):
    """scipy's MatReadError ("appears to be truncated") was exit 70, a bug report."""
    log = tmp_path / "run.mat"
    log.write_bytes(b"")
    line = cli_error(["calibrate", str(log), "--out", str(tmp_path / "fit.toml"), "--params",
                      "quanser-heli", "--columns", "time=0,theta=1"], capsys)
    assert "not a readable MATLAB file" in line and str(log) in line, line
