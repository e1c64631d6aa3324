"""A third pass over the CLI as a careless user meets it (issue 24's house pass): what a
slip of the keyboard or of tab completion must not cost. Each case is one error line,
exit status 2, no traceback, and every file as it was."""

from __future__ import annotations

from pathlib import Path

import pytest
from _support import cli_error, under_a_file_size_limit

from twin.cli.main import main
from twin.cli.presets import preset_toml
from twin.plant.params import PRESETS

RIG_LOG = "time,pitch_voltage,pitch_angle\n0.0,0.0,-0.7\n0.001,5.0,-0.7\n"


_error = cli_error


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A lab's files a careless output path may name: a parameter file, a rig's CSV log,
    a recording of a run, and a JSON summary."""
    t = tmp_path_factory.mktemp("lab files")
    rrd = t / "run 1.rrd"
    assert main(["simulate", "--duration", "0.02", "--rrd", str(rrd), "--quiet",
                 "--summary", str(t / "summary.json")]) == 0
    (t / "rig.toml").write_text(preset_toml(PRESETS["paper"]))
    (t / "rig_log.csv").write_text(RIG_LOG)
    return {"toml": t / "rig.toml", "csv": t / "rig_log.csv", "rrd": rrd,
            "json": t / "summary.json"}


#: (arguments before the output, the output option, the file it names, the kind it writes)
OVERWRITES = [
    (["simulate", "--duration", "0.01", "--quiet", "--no-rrd"], "--summary", "toml", "JSON"),
    (["simulate", "--duration", "0.01", "--quiet", "--no-rrd"], "--summary", "rrd", "JSON"),
    (["simulate", "--duration", "0.01", "--quiet"], "--rrd", "toml", "recording"),
    (["simulate", "--duration", "0.01", "--quiet"], "--rrd", "csv", "recording"),
    (["replay", "{rrd}"], "--export", "csv", "export"),
    (["replay", "{rrd}", "--resim"], "--resim-out", "toml", "recording"),
    (["replay", "{rrd}", "--resim"], "--summary", "csv", "JSON"),
    (["replay", "{rrd}"], "--repair", "toml", "recording"),
    (["replay", "{rrd}", "{rrd}", "--compare"], "--compare-out", "csv", "recording"),
    (["validate", "{csv}", "--params", "paper", "--controller", "pid"], "--rrd", "toml",
     "recording"),
    (["validate", "{csv}", "--params", "paper", "--controller", "pid"], "--summary", "rrd",
     "JSON"),
]


@pytest.mark.parametrize("before, option, victim, kind", OVERWRITES,
                         ids=[f"{c[0][0]} {c[1]} over {c[2]}" for c in OVERWRITES])
def test_an_output_never_replaces_a_file_of_another_kind(files, capsys, before, option,
                                                         victim, kind) -> None:
    """``--rrd rig.toml`` (tab completion's slip) replaced the parameter file with a
    recording, ``--export rig_log.csv`` a rig's log with an export, ``--summary run.rrd``
    a recording with JSON. An output may replace an earlier output of its kind (a run
    repeated), never another file."""
    args = [a.format(**{k: str(v) for k, v in files.items()}) for a in before]
    victim_path = files[victim]
    was = victim_path.read_bytes()
    line = _error([*args, option, str(victim_path)], capsys)
    assert option in line and "refusing to overwrite it" in line and kind in line, line
    assert victim_path.read_bytes() == was


def test_an_output_replaces_an_earlier_output_of_its_kind(files, tmp_path) -> None:
    """A repeated command still writes over its last outputs (and an empty file)."""
    rrd, summary, export = tmp_path / "again.rrd", tmp_path / "again.json", tmp_path / "x.csv"
    export.write_text("")
    for _ in range(2):
        assert main(["simulate", "--duration", "0.01", "--quiet", "--rrd", str(rrd),
                     "--summary", str(summary)]) == 0
        assert main(["replay", str(rrd), "--export", str(export)]) == 0
    assert rrd.read_bytes()[:4] == b"RRF2" and summary.read_text().startswith("{")
    assert export.read_text().startswith('"step","time_s"')


def _foreign_rrd(path: Path) -> Path:
    """A valid rerun recording of another program (its own application id)."""
    import rerun as rr

    rec = rr.RecordingStream("someone_else")
    rec.save(str(path))
    for i in range(5):
        rec.set_time("t", duration=0.1 * i)
        rec.log("value", rr.Scalars(float(i)))
    rec.flush()
    rec.disconnect()
    return path


def test_repairing_another_programs_recording_leaves_no_copy(tmp_path, capsys) -> None:
    """``replay OTHER.rrd --repair`` wrote OTHER.repaired.rrd, then failed naming the copy
    (not the file given) and left it behind."""
    other = _foreign_rrd(tmp_path / "other prog.rrd")
    was = other.read_bytes()
    line = _error(["replay", str(other), "--repair"], capsys)
    assert f"{other}: no repaired copy written: not a heli2dof recording" in line, line
    assert "someone_else" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other prog.rrd"]
    assert other.read_bytes() == was


@pytest.mark.parametrize("signum", [2, 15])
def test_a_stop_signal_during_an_import_is_a_stop_not_an_internal_error(signum, capsys,
                                                                       monkeypatch) -> None:
    """Ctrl-C while ``validate`` imported MuJoCo printed "internal error: ImportError:
    initialization failed (a bug: ...)": a signal that lands while a C extension
    initialises becomes that ImportError, raised from the KeyboardInterrupt."""
    import signal

    from twin.cli import presets

    def importing(args):   # as ``import mujoco`` fails when the guard's StopSignal lands
        try:
            signal.raise_signal(signum)
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc
        return 0

    monkeypatch.setattr(presets, "run_presets", importing)
    code = main(["presets"])
    err = capsys.readouterr().err
    name = signal.Signals(signum).name
    assert code == 128 + signum, err
    assert err == f"heli2dof presets: stopped ({name})\n"


def test_a_short_run_onto_a_nearly_full_disk_is_refused_before_it_starts(tmp_path, capsys,
                                                                         monkeypatch) -> None:
    """The room check counted 1100 B a step and nothing for the static rig, blueprint and
    metadata (about 370 kB): a 0.2 s run onto a disk with 300 KiB free passed it, filled
    the disk and left an unfinished recording and an empty summary."""
    import collections
    import shutil

    usage = collections.namedtuple("usage", "total used free")
    with monkeypatch.context() as m:
        m.setattr(shutil, "disk_usage", lambda path: usage(1 << 30, 1 << 30, 300 << 10))
        rrd = tmp_path / "run.rrd"
        line = _error(["simulate", "--duration", "0.2", "--rrd", str(rrd), "--quiet"], capsys)
    assert "does not fit: disk: needs" in line and "300 KiB free" in line, line
    assert not rrd.exists()

    from twin.cli.simulate import RRD_BYTES_PER_STEP, RRD_FIXED_BYTES

    one = tmp_path / "one step.rrd"     # the constants hold the real size of a recording
    assert main(["simulate", "--duration", "0.001", "--params", "quanser-aero", "--rrd",
                 str(one), "--quiet"]) == 0
    assert one.stat().st_size <= RRD_FIXED_BYTES + RRD_BYTES_PER_STEP


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="POSIX rlimits")
def test_a_summary_that_cannot_be_written_keeps_the_last_one_and_names_the_option(tmp_path):
    """A full disk at the end of a run truncated the earlier summary.json (to the bytes
    that fitted) and printed "error: File too large", naming no file."""
    summary = tmp_path / "run summary.json"
    assert main(["simulate", "--duration", "0.01", "--no-rrd", "--quiet", "--summary",
                 str(summary)]) == 0
    was = summary.read_bytes()
    assert len(was) > 1000
    done = under_a_file_size_limit(["simulate", "--duration", "0.02", "--no-rrd", "--quiet",
                                     "--summary", summary.name], 1000, tmp_path)
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith(
        f"heli2dof simulate: error: --summary {summary.name}: cannot write it: "), lines
    assert "earlier file there is left as it was" in lines[0]
    assert summary.read_bytes() == was
    assert sorted(p.name for p in tmp_path.iterdir()) == [summary.name]   # no temporary
    assert "RMS error" in done.stdout       # the summary was printed all the same


def test_a_summary_follows_a_symlink_and_writes_a_device_in_place(tmp_path) -> None:
    """The rename is for regular files: a symlink's target is replaced (the link stays)
    and a device such as /dev/null is written, never replaced."""
    target = tmp_path / "real.json"
    target.write_text("{}\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert main(["simulate", "--duration", "0.01", "--no-rrd", "--quiet", "--summary",
                 str(link)]) == 0
    assert link.is_symlink() and target.read_text().startswith('{\n  "controller"')
    assert main(["simulate", "--duration", "0.01", "--no-rrd", "--quiet", "--summary",
                 "/dev/null"]) == 0
    assert Path("/dev/null").is_char_device()


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_ctrl_c_during_an_export_keeps_the_earlier_export(files, tmp_path, monkeypatch,
                                                          suffix) -> None:
    """An interrupted ``replay --export`` removed its half-written file, and with it the
    complete export an earlier command had written there. The export is now written beside
    and renamed when whole. (The interrupt is a real SIGINT, raised once the streamed
    windows have been written, before the file is closed.)"""
    import signal

    from twin.recording import replay as replay_mod

    out = tmp_path / f"the export{suffix}"
    assert main(["replay", str(files["rrd"]), "--export", str(out)]) == 0
    was = out.read_bytes()
    with replay_mod.stream_recording(files["rrd"]) as stream:
        windows = stream.windows

        def interrupted(rows=None):
            yield from windows(rows)
            signal.raise_signal(signal.SIGINT)

        monkeypatch.setattr(stream, "windows", interrupted)
        # Python's own SIGINT handler, whatever the test process inherited: under
        # `nohup ... &` SIGINT starts ignored and raise_signal would raise nothing.
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            with pytest.raises(KeyboardInterrupt):
                replay_mod.export_recording(stream, out)
        finally:
            signal.signal(signal.SIGINT, previous)
    assert out.read_bytes() == was
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
    with replay_mod.stream_recording(files["rrd"]) as stream:     # and it writes whole again
        replay_mod.export_recording(stream, out)
    assert out.read_bytes() == was


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="POSIX rlimits")
def test_a_recording_cut_short_by_a_full_disk_is_an_error_not_a_success(tmp_path) -> None:
    """rerun's file sink logs a failed write (a full disk, a file size limit) and raises
    nothing: the run said "recording: RUN.rrd, view it" and exited 0 over a file without
    its footer. Now: the summary is printed, the error line names --rrd and the repair."""
    done = under_a_file_size_limit(["simulate", "--duration", "0.3", "--rrd", "cut.rrd",
                                     "--quiet"], 400_000, tmp_path)
    cut = tmp_path / "cut.rrd"
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2, done.stderr
    assert lines[-1].startswith("heli2dof simulate: error: --rrd cut.rrd: the recording is "
                                "unfinished: its writer failed after 391 KiB"), lines
    assert "heli2dof replay cut.rrd --repair" in lines[-1]
    assert "Traceback" not in done.stderr and "view it" not in done.stdout
    assert "RMS error" in done.stdout
    from twin.recording.replay import has_footer, load_recording

    assert not has_footer(cut) and cut.stat().st_size == 400_000
    assert load_recording(cut).unfinished    # what was written can still be read
    whole = tmp_path / "whole.rrd"
    assert main(["simulate", "--duration", "0.01", "--rrd", str(whole), "--quiet"]) == 0
    assert has_footer(whole)


def test_a_log_that_is_a_folder_or_runs_backwards_is_named_plainly(tmp_path, capsys) -> None:
    """``validate .`` said "no such file" of a folder that exists; a log whose time runs
    backwards was shown in numpy's repr: "(np.float64(0.1) -> np.float64(0.099) s)"."""
    line = _error(["validate", str(tmp_path), "--params", "paper", "--controller", "pid"],
                  capsys)
    assert f"{tmp_path}: is a folder, expected a log file" in line
    log = tmp_path / "backwards.csv"
    log.write_text("time,pitch_voltage,pitch_angle\n" + "".join(
        f"{t},1.0,0.0\n" for t in (0.0, 0.001, 0.003, 0.002, 0.004)))
    line = _error(["calibrate", str(log), "--params", "paper", "--lock", "yaw", "--columns",
                   "time=time,Vp=pitch_voltage,theta=pitch_angle", "--quiet", "--out",
                   str(tmp_path / "fit.toml")], capsys)
    assert "is not increasing at sample 3 (0.003 -> 0.002 s)" in line, line


def test_runs_started_in_the_same_second_keep_their_own_recordings(tmp_path,
                                                                   monkeypatch) -> None:
    """The default recording name has a resolution of one second: a shell loop over seeds
    (``for s in 1 2 3; do heli2dof simulate --seed $s ...``) wrote every run in the same
    second to one file, each run overwriting the last. (The clock is held at one second.)"""
    import time

    from twin.recording.replay import load_recording

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(time, "strftime", lambda fmt, *a: "20261221-101500")
    for seed in (1, 2, 3):
        assert main(["simulate", "--duration", "0.01", "--seed", str(seed), "--quiet",
                     "--reference", "step"]) == 0
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == ["annibocc-paper-20261221-101500-2.rrd",
                     "annibocc-paper-20261221-101500-3.rrd",
                     "annibocc-paper-20261221-101500.rrd"]
    seeds = [load_recording(tmp_path / "runs" / n).meta["seed"] for n in names]
    assert seeds == [2, 3, 1]


def test_ctrl_c_while_a_resimulation_is_written_keeps_the_earlier_one(files, tmp_path,
                                                                     monkeypatch) -> None:
    """``replay --resim`` truncated RUN.resim.rrd when it began to write, so Ctrl-C while
    it wrote lost the earlier, complete re-simulation. (A real SIGINT, raised as the
    recorder finishes the file.)"""
    import signal

    from twin.recording import recorder
    from twin.recording.replay import has_footer, load_recording

    out = tmp_path / "the resim.rrd"
    args = ["replay", str(files["rrd"]), "--resim", "--resim-out", str(out)]
    assert main(args) == 0
    was = out.read_bytes()
    finish = recorder.Recorder.finish

    def interrupted(self, result):
        signal.raise_signal(signal.SIGINT)
        return finish(self, result)

    monkeypatch.setattr(recorder.Recorder, "finish", interrupted)
    assert main(args) == 130
    assert out.read_bytes() == was and has_footer(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
    monkeypatch.undo()
    assert main(args) == 0 and load_recording(out).n == load_recording(files["rrd"]).n


def test_ctrl_c_while_a_comparison_is_written_keeps_the_earlier_one(files, tmp_path,
                                                                   monkeypatch) -> None:
    """``replay --compare --compare-out`` truncated its file as it began to write. (A real
    SIGINT, raised as the last run's series is sent.)"""
    import signal

    from twin.recording import compare

    out = tmp_path / "the comparison.rrd"
    args = ["replay", str(files["rrd"]), str(files["rrd"]), "--compare", "--compare-out",
            str(out)]
    monkeypatch.setattr("twin.cli.replay._open_viewer", lambda args, paths: 0)
    assert main(args) == 0
    was = out.read_bytes()
    send, sent = compare._send, []

    def interrupted(rec, *rest):
        sent.append(1)
        if len(sent) == 5:
            signal.raise_signal(signal.SIGINT)
        return send(rec, *rest)

    monkeypatch.setattr(compare, "_send", interrupted)
    assert main(args) == 130
    assert out.read_bytes() == was
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
