"""Careless inputs a user met after the careless-input table (issue 24's review): each is
one error line that says what is wrong with it, exit status 2, and nothing printed before."""

from __future__ import annotations

import pytest
from _support import cli_error

from twin.cli.main import main


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rrd = tmp_path_factory.mktemp("rec") / "run.rrd"
    assert main(["simulate", "--duration", "0.01", "--params", "quanser-heli",
                 "--controller", "pid", "--rrd", str(rrd), "--quiet"]) == 0
    return rrd


_error = cli_error


@pytest.mark.parametrize("uri", ["udpin:127.0.0.1:99999", "udpout:127.0.0.1:65536",
                                 "tcp:127.0.0.1:70000"])
def test_a_port_out_of_range_is_named_as_such(uri, capsys) -> None:
    line = _error(["simulate", "--rig", uri, "--no-rrd", "--quiet"], capsys)
    port = uri.rpartition(":")[2]
    assert f"port {port} is out of range (1-65535" in line
    assert "expected" not in line   # the form is right: the number is not


def test_a_bad_uri_form_is_still_a_bad_form(capsys) -> None:
    line = _error(["simulate", "--rig", "udpin:127.0.0.1", "--no-rrd", "--quiet"], capsys)
    assert "expected udpin:HOST:PORT" in line


@pytest.mark.parametrize("spec, says", [
    ("estop@nan", "time 'nan' is not a finite number of seconds"),
    ("freeze@inf", "time 'inf' is not a finite number of seconds"),
    ("estop@-1", "time must be >= 0 s"),
    ("drop:nan", "'nan' is not a finite number"),
    ("delay:inf@1", "'inf' is not a finite number"),
])
def test_an_injected_fault_at_a_non_finite_time_says_so(spec, says, capsys) -> None:
    line = _error(["rig", "--inject", spec], capsys)
    assert says in line and spec in line


def test_replay_checks_params_before_it_prints_the_recording(recording, capsys) -> None:
    line = _error(["replay", str(recording), "--resim", "--params", "garbage"], capsys)
    assert "--params" in line and "garbage" in line
    assert not recording.with_suffix(".resim.rrd").exists()
    # --params alone would be ignored: refused, naming --resim
    line = _error(["replay", str(recording), "--params", "paper"], capsys)
    assert "add --resim" in line


@pytest.mark.parametrize("extra", [["--params", "paper"], ["--summary", "s.json"],
                                   ["--resim-out", "r.rrd"]])
def test_compare_refuses_what_it_would_ignore(recording, extra, capsys) -> None:
    line = _error(["replay", str(recording), str(recording), "--compare", *extra], capsys)
    assert f"({extra[0]} given)" in line


@pytest.mark.parametrize("addr, says", [
    ("127.0.0.1:9876", "not a viewer address: expected rerun+http://HOST:PORT/proxy"),
    ("garbage", "not a viewer address"),
    ("rerun+http://127.0.0.1:99999/proxy", "port 99999 is out of range (1-65535)"),
    ("rerun+http://127.0.0.1:x/proxy", "port 'x' is not a number"),
])
def test_a_bad_viewer_address_is_an_error_not_a_crash(addr, says, capsys) -> None:
    """(rerun's sink raised RuntimeError for these mid-start: exit 70, "internal error")."""
    line = _error(["simulate", "--connect", addr, "--duration", "0.01", "--quiet"], capsys)
    assert "--connect" in line and says in line


def test_output_into_a_closed_pipe_ends_quietly_with_status_141(tmp_path) -> None:
    """``heli2dof presets | head -0``: the reader left before the first line; no "error:
    Broken pipe", no traceback, the status a shell gives a program SIGPIPE ended."""
    import subprocess
    import sys
    from pathlib import Path

    heli2dof = Path(sys.executable).with_name("heli2dof")
    proc = subprocess.Popen([str(heli2dof), "presets"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()           # the reader is gone before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert err == ""
