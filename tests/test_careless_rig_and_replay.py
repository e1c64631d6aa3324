"""Careless recordings and rig URIs (session 8's house pass over replay and the rig link):
each is one error line naming the file or the option and its value, the exit status the
README's table states, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from _support import cli_error

from twin.cli.main import main
from twin.recording.replay import RecordingError, load_recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    rrd = tmp_path_factory.mktemp("rec") / "run.rrd"
    assert main(["simulate", "--duration", "0.3", "--params", "quanser-aero",
                 "--controller", "lqr", "--rrd", str(rrd), "--quiet"]) == 0
    return rrd


def _cut_before_its_first_step(rrd: Path, out: Path) -> Path:
    """``rrd`` cut (its writer killed) where its metadata is read and no step is."""
    data = rrd.read_bytes()
    for cut in range(512, len(data), 512):
        out.write_bytes(data[:cut])
        try:
            if load_recording(out).n == 0:
                return out
        except RecordingError:   # cut inside the metadata: not yet a recording of heli2dof
            continue
    raise AssertionError(f"no cut of {rrd} reads as a recording of 0 steps")


def test_compare_with_a_recording_cut_before_its_first_step_names_it(recording, tmp_path,
                                                                      capsys) -> None:
    """``replay A.rrd CUT.rrd --compare`` was an internal error (exit 70: ValueError from
    the legend's placement) when CUT was an unfinished file holding no step yet."""
    cut = _cut_before_its_first_step(recording, tmp_path / "cut.rrd")
    capsys.readouterr()
    code = main(["replay", str(recording), str(cut), "--compare",
                 "--compare-out", str(tmp_path / "c.rrd")])
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    assert "Traceback" not in err and "internal error" not in err, err
    last = err.strip().splitlines()[-1]
    assert last == (f"heli2dof replay: error: {cut}: the recording holds no steps: "
                    "nothing to compare")
    assert not (tmp_path / "c.rrd").exists()


@pytest.mark.parametrize("args", [
    ["rig", "--listen", "udpin:nosuchhost.invalid:14560", "--duration", "0.1"],
    ["rig", "--listen", "tcpin:nosuchhost.invalid:14560", "--duration", "0.1"],
    ["simulate", "--rig", "udpin:nosuchhost.invalid:14560", "--no-rrd", "--quiet"]],
    ids=["rig-udpin", "rig-tcpin", "simulate-udpin"])
def test_a_listening_host_that_does_not_resolve_is_named_as_such(args, capsys) -> None:
    """A mistyped listening host read 'refusing to bind the non-loopback address ...
    without --allow-remote': a person told to open the rig to the network for a typo, who
    then learned with --allow-remote that the name does not resolve."""
    line = cli_error(args, capsys)
    assert "cannot resolve 'nosuchhost.invalid'" in line, line
    assert "--allow-remote" not in line, line


def test_rig_checks_its_stats_file_before_the_session(tmp_path, capsys) -> None:
    """``rig --stats FOLDER`` served its whole session and only then failed to write the
    counters (lost, exit 2 after the session); ``--stats notes.toml`` replaced the file."""
    line = cli_error(["rig", "--stats", str(tmp_path), "--duration", "0.1"], capsys)
    assert line == f"heli2dof rig: error: --stats {tmp_path}: is a folder, expected a file path"
    notes = tmp_path / "notes.toml"
    notes.write_text("k_a = 0.3\n")
    line = cli_error(["rig", "--stats", str(notes), "--duration", "0.1"], capsys)
    assert line.startswith(f"heli2dof rig: error: --stats {notes}: ") and "JSON" in line
    assert notes.read_text() == "k_a = 0.3\n"


@pytest.mark.parametrize("option", ["--rrd", "--summary"])
def test_simulate_checks_its_outputs_before_it_opens_the_rig(option, tmp_path, monkeypatch,
                                                             capsys) -> None:
    """``simulate --rig udpout:... --rrd FOLDER`` opened the rig (a MAVLink rig's session
    began: handshake, parameters, the owner claimed) and only then refused the output."""
    import twin.cli.simulate as simulate
    from twin.hal.base import RigError

    opened = []

    def open_rig(uri, **kw):
        opened.append(uri)
        raise RigError(f"{uri}: opened")

    monkeypatch.setattr(simulate, "open_rig", open_rig)
    args = ["simulate", "--rig", "udpout:127.0.0.1:14599", "--duration", "0.1", "--quiet",
            option, str(tmp_path)]
    line = cli_error(args + (["--no-rrd"] if option == "--summary" else []), capsys)
    assert line.startswith(f"heli2dof simulate: error: {option} {tmp_path}: is a folder"), line
    assert opened == []


@pytest.mark.parametrize("out, action", [("--resim-out", "--resim"),
                                         ("--compare-out", "--compare")])
def test_replay_refuses_an_output_of_an_action_not_asked_for(recording, out, action,
                                                             tmp_path, capsys) -> None:
    """``replay RUN.rrd --export e.csv --resim-out r.rrd`` (--resim forgotten) exported,
    exit 0, and ignored --resim-out: no r.rrd, no word why."""
    r = tmp_path / "r.rrd"
    line = cli_error(["replay", str(recording), "--export", str(tmp_path / "e.csv"),
                      out, str(r)], capsys)
    assert line == f"heli2dof replay: error: {out} {r}: is the output of {action}: add {action}"
    assert not r.exists() and not (tmp_path / "e.csv").exists()


@pytest.mark.parametrize("uri, says", [
    ("udpout:127.0.0.1", "bad MAVLink URI 'udpout:127.0.0.1': expected udpout:HOST:PORT"),
    ("udpout:", "bad MAVLink URI 'udpout:': expected udpout:HOST:PORT"),
    ("tcp:127.0.0.1:70000", "port 70000 is out of range"),
    ("nosuch:1", "unsupported rig URI 'nosuch:1'"),
    ("udpout:127.0.0.1:14599?nosuch=1", "unknown rig URI option 'nosuch'"),
    ("quanser:aeroo@0", "unknown quanser rig 'aeroo'"),
    ("sim:nosuch", "sim:nosuch: unknown parameter set 'nosuch'")])
def test_simulate_names_rig_for_a_uri_of_the_wrong_form(uri, says, capsys) -> None:
    """``simulate --rig udpout:127.0.0.1`` read 'error: bad MAVLink URI ...': the value,
    never the option it was given to."""
    line = cli_error(["simulate", "--rig", uri, "--no-rrd", "--quiet"], capsys)
    assert line.startswith("heli2dof simulate: error: --rig") and says in line, line


@pytest.mark.parametrize("value", ["0", "-5", "100", "1000", "high"])
def test_rig_refuses_a_realtime_priority_out_of_its_range_at_parse(value, capsys) -> None:
    """``rig --rt-priority 1000`` (the help says 1-99) served, the OS refused it with a
    warning ('Invalid argument') and the thread ran at normal priority."""
    line = cli_error(["rig", "--rt-priority", value, "--duration", "0.1"], capsys)
    assert line.startswith("heli2dof rig: error: argument --rt-priority: must be an integer "
                           f"in [1, 99], got '{value}'"), line


@pytest.mark.parametrize("extra", [[], ["--export", "e.csv"]], ids=["alone", "export"])
def test_replay_refuses_a_summary_with_no_figures_to_hold(recording, extra, tmp_path,
                                                          capsys, monkeypatch) -> None:
    """``replay RUN.rrd --summary s.json`` (with or without --export) wrote a summary of
    ``{"recording": "RUN.rrd"}`` and exit 0 (or the viewer's error): the --resim /
    --controller figures it is for were never asked for."""
    monkeypatch.chdir(tmp_path)
    s = tmp_path / "s.json"
    line = cli_error(["replay", str(recording), *extra, "--summary", str(s)], capsys)
    assert line.startswith(f"heli2dof replay: error: --summary {s}: holds the figures of "
                           "--resim or --controller"), line
    assert not s.exists() and not (tmp_path / "e.csv").exists()


def test_rig_refuses_a_realtime_priority_it_would_ignore_in_lockstep(capsys) -> None:
    """``rig --lockstep --rt-priority 50`` served, exit 0, with no word that a lockstep rig
    has no watchdog thread to raise (RigServer builds none)."""
    line = cli_error(["rig", "--lockstep", "--rt-priority", "50", "--duration", "0.1"],
                     capsys)
    assert line == ("heli2dof rig: error: --rt-priority 50: sets the free-running watchdog's "
                    "thread; a --lockstep rig has none")
