"""A fourth pass over the CLI as an attacker and a careless lab user meet it (session 7's
house pass): bad parameter files, references, rig URIs and counts. Each case is one error
line that names the option or field and the value, exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from _support import cli_error, under_a_file_size_limit

from twin.cli.main import main
from twin.cli.presets import preset_toml
from twin.plant.params import PRESETS, ParameterError, load_params

_error = cli_error


def _toml(tmp: Path, key: str, line: str) -> Path:
    """The paper preset's file with the line of ``key`` replaced by ``line``."""
    path = tmp / f"{key}.toml"
    path.write_text("\n".join(line if ln.startswith(f"{key} =") else ln
                              for ln in preset_toml(PRESETS["paper"]).splitlines()) + "\n")
    return path


#: (field, its line in the file): numbers the model cannot hold (1 / dt^2, kappa^2 overflow
#: or divide by zero: exit 70 in every command that builds a twin) or whose steps never end
BEYOND = [("control_rate_hz", "control_rate_hz = 1e308"), ("kappa", "kappa = 1e308"),
          ("physics_substeps", "physics_substeps = 1000000000")]


@pytest.mark.parametrize("field, line", BEYOND, ids=[b[0] for b in BEYOND])
def test_a_parameter_file_beyond_what_the_model_can_hold_names_its_field(field, line,
                                                                        tmp_path) -> None:
    with pytest.raises(ParameterError, match=f"field '{field}'"):
        load_params(_toml(tmp_path, field, line))


def test_every_command_refuses_a_rate_or_slope_the_model_cannot_hold(tmp_path,
                                                                     capsys) -> None:
    rate = _toml(tmp_path, "control_rate_hz", "control_rate_hz = 1e308")
    kappa = _toml(tmp_path, "kappa", "kappa = 1e308")
    for args, field in (
            (["simulate", "--params", str(rate), "--duration", "0.01", "--no-rrd", "--quiet"],
             "control_rate_hz"),
            (["rig", "--plant", f"sim:{kappa}", "--duration", "0.1"], "kappa"),
            (["check-rig", f"sim:{kappa}", "--yes"], "kappa"),
            (["sweep", "--controller", "pid", "-n", "2", "--params", str(rate), "--out",
              str(tmp_path / "sweep"), "--quiet", "--no-plots", "--duration", "0.1"],
             "control_rate_hz")):
        line = _error(args, capsys)
        assert f"field '{field}'" in line and "1e+308" in line, line


@pytest.mark.parametrize("option", ["--pulse-s", "--settle-s", "--rest-s", "--turn-s"])
def test_check_rig_refuses_a_step_time_it_could_not_count_or_would_never_end(option,
                                                                             capsys) -> None:
    """``--settle-s 1e308`` was exit 70 (its sample count overflowed), ``1e9`` a bring-up
    that never ended."""
    for value in ("1e308", "1e9"):
        line = _error(["check-rig", "sim:paper", "--yes", "--yaw-turn", option, value],
                      capsys)
        assert option in line and value in line and "at most 600 s" in line, line


def test_rig_names_the_option_of_a_bad_twin_and_refuses_two_sets(capsys) -> None:
    """``rig --plant sim:paper --params quanser-heli`` served paper and dropped --params
    without a word; ``--plant sim:papr`` said 'cannot serve on udpin:...' (the --listen
    address) rather than name --plant."""
    line = _error(["rig", "--plant", "sim:paper", "--params", "quanser-heli", "--duration",
                   "0.1"], capsys)
    assert "--plant sim:paper" in line and "--params quanser-heli" in line, line
    line = _error(["rig", "--plant", "sim:papr", "--duration", "0.1"], capsys)
    assert "--plant sim:papr" in line and "udpin" not in line, line
    line = _error(["rig", "--params", "papr", "--duration", "0.1"], capsys)
    assert "--params papr" in line and "udpin" not in line, line


def _step_csv(t: Path) -> Path:
    """A 5 s pitch step log (CSV, SI units): the beam rises off its stop after the step (a
    log in which nothing moves is refused: tests/test_careless_calibrate_flat.py)."""
    lines = ["time,pitch_voltage,pitch_angle"] + [
        f"{k / 1000},{5.0 if k > 500 else 0.0},{-0.7 + 1e-4 * max(k - 500, 0):.4f}"
        for k in range(5000)]
    (t / "step.csv").write_text("\n".join(lines) + "\n")
    return t / "step.csv"


#: (``--reference``, what its error line must say): a colon with nothing after it took the
#: default silently; an infinite uncertainty was 'must be >= 0'; a value the parameter set
#: refuses did not name --reference
REFERENCES = [("m=1.0:", "'m=1.0:': no uncertainty after ':'"),
              ("L=0.2: ", "'L=0.2: ': no uncertainty after ':'"),
              ("m=1.0:1e400", "'1e400' is not finite"),
              ("m=-1", "--reference m=-1: field 'm' must be > 0"),
              ("B1=-0.3", "--reference B1=-0.3: field 'B1'")]


@pytest.mark.parametrize("reference, said", REFERENCES, ids=[r[0] for r in REFERENCES])
def test_calibrate_names_a_careless_reference(reference, said, tmp_path, capsys) -> None:
    line = _error(["calibrate", str(_step_csv(tmp_path)), "--params", "paper", "--lock", "yaw",
                   "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle", "--quiet",
                   "--out", str(tmp_path / "fit.toml"), "--reference", reference], capsys)
    assert said in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.csv"]   # nothing written


#: (arguments with {out} for the output, the output's option): files a lab keeps that were
#: truncated by Path.write_text, so a full disk as they were written lost the earlier one
#: (and came out as exit 70, 'a bug')
WHOLE = [(["calibrate", "{log}", "--params", "paper", "--lock", "yaw", "--columns",
           "time=time,Vp=pitch_voltage,theta=pitch_angle", "--score-only", "--quiet",
           "--summary", "{out}"], "--summary"),
         (["check-rig", "sim:quanser-heli", "--yes", "--rest-s", "0.05", "--pulse-s", "0.2",
           "--settle-s", "0.05", "--report", "{out}"], "--report"),
         (["rig", "--listen", "udpin:127.0.0.1:0", "--duration", "0.2", "--stats", "{out}"],
          "--stats")]


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="POSIX rlimits")
@pytest.mark.parametrize("args, option", WHOLE, ids=[f"{w[0][0]} {w[1]}" for w in WHOLE])
def test_an_output_that_cannot_be_written_keeps_the_earlier_one(args, option,
                                                                tmp_path) -> None:
    out = tmp_path / "earlier.json"
    was = "{" + " " * 4000 + "}\n"   # an earlier output, larger than the limit
    out.write_text(was)
    log = _step_csv(tmp_path)
    done = under_a_file_size_limit([a.format(out=out.name, log=log.name) for a in args], 60,
                                   tmp_path)
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert lines[-1].startswith(f"heli2dof {args[0]}: error: {option} {out.name}: cannot "
                                "write it: "), lines
    assert out.read_text() == was
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, log.name])


def test_sweep_refuses_more_runs_than_its_table_can_hold_before_it_starts(tmp_path, capsys,
                                                                          monkeypatch) -> None:
    """``sweep -n 1e12`` started, listing its 1e9 batches (700 MB after 20 s, growing); no
    sweep whose run table exceeds the memory can finish. (The sweep itself must not start:
    here it would raise.)"""
    import twin.cli.sweep
    import twin.run.runlog
    import twin.sweep.runner

    def started(*args, **kw):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(twin.sweep.runner, "run_sweep", started)
    monkeypatch.setattr(twin.run.runlog, "available_memory", lambda: 2**30)
    out = tmp_path / "sweep"
    for n in (10**12, 2**30 // getattr(twin.cli.sweep, "SWEEP_RUN_BYTES", 5 * 1024) + 1):
        line = _error(["sweep", "--controller", "pid", "-n", str(n), "--out", str(out),
                       "--quiet", "--no-plots"], capsys)
        assert f"--n {n}:" in line and "GiB" in line and "1.0 GiB is available" in line, line
    assert not out.exists()


def test_a_huge_gain_s_summary_stays_a_table(tmp_path, capsys) -> None:
    """``--gain kp=1e308`` ran (a finite gain) and printed max |u_d| in 308 digits a cell,
    a line 600 columns wide."""
    assert main(["simulate", "--controller", "pid", "--gain", "kp=1e308", "--duration",
                 "0.01", "--no-rrd", "--quiet"]) in (0, 1)
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if "max |u_d|" in ln)
    assert len(row) < 80 and "e+" in row, row


def test_a_toml_file_saved_with_a_byte_order_mark_reads(tmp_path) -> None:
    """A parameter or gains file saved by Windows Notepad ('UTF-8 with BOM') was 'not valid
    TOML: Invalid statement (at line 1, column 1)'."""
    params = tmp_path / "rig.toml"
    params.write_text("\ufeff" + preset_toml(PRESETS["quanser-heli"]), encoding="utf-8")
    gains = tmp_path / "gains.toml"
    gains.write_text("\ufeffkp = [2.0, 2.0]\n", encoding="utf-8")
    assert load_params(params) == PRESETS["quanser-heli"].replace(name=load_params(
        params).name)
    assert main(["simulate", "--params", str(params), "--controller", "pid", "--gains",
                 str(gains), "--duration", "0.01", "--no-rrd", "--quiet"]) in (0, 1)


def test_calibrate_refuses_an_empty_or_repeated_fit_and_a_log_given_twice(tmp_path,
                                                                           capsys) -> None:
    """``--fit m,m`` and the same LOG twice were fitted (the log weighed double) without a
    word; ``--fit ,`` listed thirteen 'not in --fit' reasons for 'nothing to fit'."""
    log = _step_csv(tmp_path)
    args = ["calibrate", str(log), "--params", "paper", "--lock", "yaw", "--columns",
            "time=time,Vp=pitch_voltage,theta=pitch_angle", "--quiet", "--out",
            str(tmp_path / "fit.toml")]
    line = _error([*args, "--fit", ","], capsys)
    assert "--fit ',': names no parameter" in line, line
    line = _error([*args, "--fit", "Jp,m,m"], capsys)
    assert "--fit Jp,m,m: m given twice" in line, line
    (tmp_path / "link.csv").symlink_to(log)   # the same file under another name
    line = _error([args[0], str(log), str(tmp_path / "link.csv"), *args[2:]], capsys)
    assert f"LOG {tmp_path / 'link.csv'} given twice" in line, line
    (tmp_path / "link.csv").unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.csv"]


@pytest.mark.parametrize("command", [
    ["simulate", "--no-rrd", "--quiet"], ["simulate", "--quiet", "--rrd", "{t}/run.rrd"],
    ["sweep", "--controller", "pid", "-n", "2", "--out", "{t}/sweep", "--quiet", "--no-plots"],
    ["tune", "--controller", "pid", "--trials", "1", "--out", "{t}/tune"]],
    ids=["simulate", "simulate --rrd", "sweep", "tune"])
def test_a_duration_of_more_steps_than_a_run_counts_is_refused(command, tmp_path,
                                                               capsys) -> None:
    """``--duration 1e308`` was exit 70: int(round(inf)) steps."""
    args = [a.format(t=tmp_path) for a in command] + ["--duration", "1e308"]
    line = _error(args, capsys)
    assert "--duration 1e+308 s is inf control steps" in line, line
    assert list(tmp_path.iterdir()) == []


def test_sweep_into_a_file_names_out(tmp_path, capsys) -> None:
    """``sweep --out FILE`` said 'FILE: File exists', naming no option; the file is kept."""
    afile = tmp_path / "notes.txt"
    afile.write_text("a lab's notes\n")
    line = _error(["sweep", "--controller", "pid", "-n", "2", "--duration", "0.1", "--out",
                   str(afile), "--quiet", "--no-plots"], capsys)
    assert f"--out {afile}" in line, line
    assert afile.read_text() == "a lab's notes\n"
