"""Offline replay: re-simulation, re-control, export, and clear errors on bad input."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
import rerun as rr

from controllers import make_controller, make_reference
from twin.cli.main import main
from twin.hal import open_rig
from twin.plant.params import load_params
from twin.recording.recorder import SCHEMA, RecordingError, recorder_for_cli
from twin.recording.replay import (
    export_recording,
    load_recording,
    recontrol,
    rerun_executable,
    resim_recording_id,
    resimulate,
    stream_recording,
    write_resim_recording,
)
from twin.run.loop import RunResult, run_closed_loop
from twin.run.scenario import run_metadata


def record(path: Path, duration: float, *, params: str = "paper",
           chunk_rows: int | None = None) -> RunResult:
    """A short run of ANNIBOCC on the twin (backlash on), recorded to ``path`` (in chunks of
    at most ``chunk_rows`` rows: a real-time run's, about 250; default the recorder's)."""
    plant = load_params(params)
    controller = make_controller("annibocc", plant.model(), plant.control_period,
                                 rng=np.random.default_rng(3))
    reference = make_reference("paper")
    rig = open_rig("sim:", params=plant, backlash=True)
    meta = run_metadata(controller=controller, plant=plant, nominal=plant, reference=reference,
                        duration=duration, rig_uri="sim:", backlash=True, seed=3)
    sink = recorder_for_cli(rrd_path=path, model_params=plant,
                            **({} if chunk_rows is None else {"chunk_rows": chunk_rows}))
    return run_closed_loop(controller, rig, reference, duration, sink=sink, meta=meta)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, RunResult]:
    path = tmp_path_factory.mktemp("replay") / "run.rrd"
    return path, record(path, 1.5)


def test_resim_of_a_sim_recording_diverges_at_most_1e_9(run):
    rec = load_recording(run[0])
    res = resimulate(rec)
    assert res.compared_to == "true"
    assert np.all(res.max_divergence_rad <= 1e-9), res.max_divergence_rad
    assert res.summary()["max_tau_divergence_v"] == [0.0, 0.0]
    assert len(res.steps) == 1500


def test_resim_on_other_params_shows_the_model_gap(run):
    rec = load_recording(run[0])
    other = load_params("paper").replace(name="paper-heavier", m=1.2)
    res = resimulate(rec, other)
    assert np.all(res.max_divergence_rad > 1e-6)
    assert np.all(res.rms_divergence_rad <= res.max_divergence_rad)


def test_resim_recording_is_a_recording_replay_export_and_resim_read(run, tmp_path):
    import rerun.chunk as rrc

    rec = load_recording(run[0])
    res = resimulate(rec)
    out = write_resim_recording(rec, res, tmp_path / "run.resim.rrd")
    (store,) = rrc.RrdReader(out).recordings()
    assert store.recording_id == resim_recording_id(rec.recording_id) != rec.recording_id
    paths = {c.entity_path for c in rrc.RrdReader(out).stream().to_chunks()}
    assert {"/resim/tracking/pitch", "/resim/rate/yaw", "/resim/divergence"} <= paths
    again = load_recording(out)
    assert again.n == rec.n and not again.unfinished
    assert again.meta["resim_of"]["recording_id"] == rec.recording_id
    np.testing.assert_array_equal(again.state("true"), res.resimulated)
    np.testing.assert_array_equal(again.pair("/input/{ax}:tau"), res.tau_resimulated)
    np.testing.assert_array_equal(again.pair("/input/{ax}:u_sent"),
                                  rec.pair("/input/{ax}:u_sent"))
    assert export_recording(again, tmp_path / "resim.csv").stat().st_size > 0
    assert np.all(resimulate(again).max_divergence_rad == 0.0)  # the twin is deterministic
    assert main(["replay", str(out), "--resim", "--resim-out",
                 str(tmp_path / "twice.rrd")]) == 0


def test_recontrol_with_the_recorded_law_reproduces_its_commands(run):
    rec = load_recording(run[0])
    same = recontrol(rec, "annibocc")
    assert same.steps_run == rec.n and same.stop_reason == "completed"
    assert same.summary()["max_command_difference_v"] == [0.0, 0.0]
    other = recontrol(rec, "pid").summary()
    assert other["steps_run"] == rec.n and min(other["max_command_difference_v"]) > 0.0


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_export_columns_match_the_logged_values(run, tmp_path, suffix):
    path, result = run
    rec = load_recording(path)
    out = export_recording(rec, tmp_path / f"signals{suffix}")
    table = pq.read_table(out) if suffix == ".parquet" else pcsv.read_csv(out)
    assert table.column_names[:2] == ["step", "time_s"]
    assert table.column_names[2:] == list(rec.signals)  # <entity path>:<series key>
    assert len(table.column_names) == 2 + sum(len(k) for k in rec.layout.values())
    lg = result.log
    np.testing.assert_array_equal(table.column("step").to_numpy(), np.arange(lg.n))
    checks = {"/tracking/pitch:true": lg.state_true[: lg.n, 0],
              "/tracking/yaw:measured": lg.state_measured[: lg.n, 1],
              "/rate/yaw:measured": lg.state_measured[: lg.n, 3],
              "/tracking/pitch:y_d": lg.y_d[: lg.n, 0],
              "/reference/accel:yaw": lg.yd_ddot[: lg.n, 1],
              "/input/yaw:tau": lg.tau[: lg.n, 1], "/input/pitch:u_d": lg.u_d[: lg.n, 0],
              "/input/pitch:u_sent": lg.u_sent[: lg.n, 0],
              "/controller:w_norm": lg.diagnostics["w_norm"][: lg.n],
              "/controller/yaw:alpha": lg.diagnostics["alpha"][: lg.n, 1],
              "/flags:saturated": lg.flags["saturated"][: lg.n].astype(float),
              "/timing:compute_s": lg.compute_s[: lg.n], "/loop:t": lg.t[: lg.n]}
    for name, expected in checks.items():
        np.testing.assert_array_equal(table.column(name).to_numpy(), expected, err_msg=name)
    for name in rec.signals:
        np.testing.assert_array_equal(table.column(name).to_numpy(), rec.signals[name])


def rechunked(src: Path, dst: Path, rows: int, *, shuffle: bool) -> Path:
    """A copy of ``src`` with its data in chunks of ``rows`` rows, in step order or
    shuffled (a file's chunks need not come in step order)."""
    import rerun.chunk as rrc

    reader = rrc.RrdReader(src)
    store = next(s for s in reader.recordings() if s.application_id == "heli2dof")
    statics, data = [], []
    for chunk in reader.stream(store=store):
        if chunk.is_static:
            statics.append(chunk)
            continue
        rb = chunk.to_record_batch()
        for start in range(0, rb.num_rows, rows):
            data.extend(rrc.Chunk.from_record_batch(rb.slice(start, rows)))
    if shuffle:   # each half shuffled: out of order, and still a first half to give out
        rng, half = np.random.default_rng(0), len(data) // 2
        data = [*(data[i] for i in rng.permutation(half)),
                *(data[half + i] for i in rng.permutation(len(data) - half))]
    rrc.LazyChunkStream.from_iter(statics + data).write_rrd(
        dst, application_id=store.application_id, recording_id=store.recording_id)
    return dst


@pytest.fixture(scope="module", params=["in step order", "shuffled"])
def small_chunks(run, request, tmp_path_factory) -> Path:
    shuffle = request.param == "shuffled"
    return rechunked(run[0], tmp_path_factory.mktemp("chunks") / "run.rrd", 100,
                     shuffle=shuffle)


def test_a_streamed_recording_is_the_loaded_one_in_batches(small_chunks):
    rec = load_recording(small_chunks)
    with stream_recording(small_chunks) as stream:
        assert (stream.n, stream.meta, stream.outcome, stream.layout) == (
            rec.n, rec.meta, rec.outcome, rec.layout)
        assert stream.signal_names == rec.signal_names
        batches = list(stream.windows(200))
    assert len(batches) >= 2
    np.testing.assert_array_equal(np.concatenate([b[0] for b in batches]), rec.steps)
    np.testing.assert_array_equal(np.concatenate([b[1] for b in batches]), rec.time_s)
    for name in rec.signals:
        np.testing.assert_array_equal(np.concatenate([b[2][name] for b in batches]),
                                      rec.signals[name], err_msg=name)


def test_a_whole_and_a_streamed_recording_share_one_definition_of_their_counts():
    """``n`` and ``signal_names`` are written once, for both forms (they were two copies)."""
    from twin.recording.replay import Recording, RecordingStream

    for name in ("n", "signal_names"):
        assert getattr(Recording, name) is getattr(RecordingStream, name), name
        assert name not in vars(Recording) and name not in vars(RecordingStream), name


def test_the_step_set_is_built_without_numpys_hashing_unique(small_chunks, monkeypatch):
    """numpy 2.4's np.unique hashes integers, about 100 times slower than a sort here: on a
    600 s run it was most of an export's time (whole 55 s, streamed 45 s; 33 s and 23 s
    without it). Reading and streaming a recording, in step order or shuffled, uses none."""
    from twin.recording import replay

    rec = load_recording(small_chunks)
    rng = np.random.default_rng(1)
    for steps in (np.arange(5), np.array([], dtype=np.int64), rng.integers(0, 50, 200),
                  np.concatenate([np.arange(100)] * 3), np.array([7])):
        np.testing.assert_array_equal(replay.sorted_unique(steps), np.unique(steps))

    def refused(*args, **kwargs):
        raise AssertionError("np.unique called")

    monkeypatch.setattr(np, "unique", refused)
    np.testing.assert_array_equal(load_recording(small_chunks).steps, rec.steps)
    with stream_recording(small_chunks) as stream:
        np.testing.assert_array_equal(stream.steps, rec.steps)


def test_in_step_order_a_stream_holds_one_batch_at_a_time(run, tmp_path):
    path = rechunked(run[0], tmp_path / "run.rrd", 100, shuffle=False)
    with stream_recording(path) as stream:
        sizes = [len(b[0]) for b in stream.windows(200)]
    assert len(sizes) >= 5 and max(sizes) <= 300, sizes


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_streamed_export_is_the_same_file_as_the_whole_table(small_chunks, tmp_path,
                                                               monkeypatch, suffix):
    """replay --export streams (issue 24): batches of 97+ steps and row groups of 500 rows
    here, so that the 1.5 s run crosses both; the bytes are those of the whole table
    written at once (Parquet: with the same row-group length, 1 Mi rows by default)."""
    from twin.recording import replay

    monkeypatch.setattr(replay, "EXPORT_ROWS", 97)
    monkeypatch.setattr(replay, "_ROW_GROUP", 500)
    table = replay.export_table(load_recording(small_chunks))
    whole = tmp_path / f"whole{suffix}"
    if suffix == ".parquet":
        pq.write_table(table, whole, row_group_size=500)
    else:
        pcsv.write_csv(table, whole)
    with stream_recording(small_chunks) as stream:
        streamed = export_recording(stream, tmp_path / f"streamed{suffix}")
    assert streamed.read_bytes() == whole.read_bytes()
    if suffix == ".parquet":
        assert pq.ParquetFile(streamed).num_row_groups == 3


def test_cli_export_streams_the_recording(run, tmp_path, monkeypatch, capsys):
    """replay --export alone never holds the whole recording (load_recording is not
    called), and writes what export_recording of the loaded recording writes."""
    from twin.cli import replay as cli_replay

    expected = export_recording(load_recording(run[0]), tmp_path / "loaded.csv")

    def refuse(path):
        raise AssertionError("replay --export loaded the whole recording")

    monkeypatch.setattr(cli_replay, "load_recording", refuse)
    assert main(["replay", str(run[0]), "--export", str(tmp_path / "x.csv")]) == 0
    assert (tmp_path / "x.csv").read_bytes() == expected.read_bytes()
    assert "signals x 1500 steps" in capsys.readouterr().out


def test_cli_resim_summary_and_controller(run, tmp_path, capsys):
    summary = tmp_path / "resim.json"
    code = main(["replay", str(run[0]), "--resim", "--summary", str(summary),
                 "--resim-out", str(tmp_path / "r.rrd"), "--controller", "smc",
                 "--export", str(tmp_path / "x.parquet")])
    assert code == 0
    body = json.loads(summary.read_text())
    assert len(body["rms_divergence_rad"]) == len(body["max_divergence_rad"]) == 2
    assert max(body["max_divergence_rad"]) <= 1e-9
    assert body["recontrol"]["controller"] == "smc"
    assert (tmp_path / "x.parquet").exists() and (tmp_path / "r.rrd").exists()
    assert "max divergence" in capsys.readouterr().out


def _foreign(path: Path) -> Path:
    rec = rr.RecordingStream("some_other_app")
    rec.save(path)
    rec.log("points", rr.Points3D([[0, 0, 0]]))
    rec.flush()
    rec.disconnect()
    return path


def _old_layout(path: Path) -> Path:
    """A heli2dof recording in the first, one-scalar-per-entity layout."""
    rec = rr.RecordingStream("heli2dof")
    rec.save(path)
    rec.log("/meta/run", rr.AnyValues(run_json=json.dumps({"controller": "pid"}),
                                      schema="heli2dof.recording/1"), static=True)
    rec.set_time("step", sequence=0)
    rec.log("/state/true/pitch", rr.Scalars(0.0))
    rec.flush()
    rec.disconnect()
    return path


@pytest.mark.parametrize("kind", ["missing", "garbage", "header_only", "foreign", "old_layout"])
def test_bad_input_gets_a_clear_error(run, tmp_path, capsys, kind):
    bad = tmp_path / f"{kind}.rrd"
    data = run[0].read_bytes()
    if kind == "garbage":
        bad.write_bytes(b"definitely not an rrd file\n" * 10)
    elif kind == "header_only":
        bad.write_bytes(data[:64])
    elif kind == "foreign":
        _foreign(bad)
    elif kind == "old_layout":
        _old_layout(bad)
    with pytest.raises(RecordingError) as err:
        load_recording(bad)
    assert str(bad) in str(err.value)
    code = main(["replay", str(bad), "--export", str(tmp_path / "x.csv")])
    captured = capsys.readouterr()
    assert code == 2
    assert "error:" in captured.err and "Traceback" not in captured.err
    if kind == "foreign":
        assert "not a heli2dof recording" in str(err.value)
    if kind == "old_layout":
        assert "heli2dof.recording/1" in str(err.value) and SCHEMA in str(err.value)


def test_export_rejects_unknown_format(run, tmp_path):
    with pytest.raises(ValueError):
        export_recording(load_recording(run[0]), tmp_path / "x.xlsx")


def test_viewers_bind_to_loopback_only():
    from twin.cli.replay import viewer_command, web_url

    native = viewer_command([Path("a.rrd")])
    web = viewer_command([Path("a.rrd"), Path("b.rrd")], web=True, web_port=9999, grpc_port=9998)
    for cmd in (native, web):
        assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
    assert "--serve-web" in web and web[-2:] == ["a.rrd", "b.rrd"]
    assert web_url(9999, 9998).startswith("http://127.0.0.1:9999/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9998")


def test_cli_rejects_unknown_export_format(run, tmp_path, capsys):
    assert main(["replay", str(run[0]), "--export", str(tmp_path / "x.xlsx")]) == 2
    assert "csv or .parquet" in capsys.readouterr().err


@pytest.fixture(scope="module")
def real_time_chunks(tmp_path_factory) -> tuple[Path, RunResult]:
    """A run recorded in the chunks of a real-time run (about 250 rows: a flush interval at
    1 kHz); a simulation faster than real time sends its rows in a few large ones."""
    path = tmp_path_factory.mktemp("replay") / "chunked.rrd"
    return path, record(path, 1.5, chunk_rows=250)


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.999])
def test_an_unfinished_recording_is_read_with_a_warning_and_repaired(real_time_chunks, tmp_path,
                                                                     caplog, fraction):
    """A file cut anywhere (a killed writer; no footer, maybe half a message) yields every
    complete chunk, and --repair writes a copy that rerun verifies and replay reads."""
    run = real_time_chunks
    data = run[0].read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * fraction)])
    full = load_recording(run[0])
    with caplog.at_level("WARNING"):
        rec = load_recording(cut)
    assert rec.unfinished and "unfinished recording" in caplog.text
    assert 0 < rec.n <= full.n
    np.testing.assert_array_equal(rec.steps, np.arange(rec.n))
    recovered = 0   # entities may be recovered up to different steps: NaN beyond
    for name, got in rec.signals.items():
        kept = np.isfinite(got)
        recovered += int(kept.sum())
        np.testing.assert_array_equal(got[kept], full.signals[name][: rec.n][kept])
    assert recovered > 0
    out = tmp_path / "fixed.rrd"
    assert main(["replay", str(cut), "--repair", str(out), "--export",
                 str(tmp_path / "x.csv")]) == 0
    assert subprocess.run([rerun_executable(), "rrd", "verify", str(out)], capture_output=True,
                          timeout=60, check=False).returncode == 0
    fixed = load_recording(out)
    assert not fixed.unfinished and fixed.n == rec.n


@pytest.mark.parametrize("option", ["--summary", "--resim-out", "--compare-out"])
def test_no_output_overwrites_a_recording_being_read(run, tmp_path, capsys, option):
    # `replay a.rrd --resim --resim-out a.rrd` replaced the recording by its re-simulation
    # ("view both: rerun a.rrd a.rrd"); --repair already refused this
    victim = tmp_path / "victim.rrd"
    victim.write_bytes(run[0].read_bytes())
    before = victim.read_bytes()
    args = {"--summary": [str(victim), "--resim", "--summary", str(victim)],
            "--resim-out": [str(victim), "--resim", "--resim-out", str(victim)],
            "--compare-out": [str(run[0]), str(victim), "--compare", "--compare-out",
                              str(victim)]}[option]
    assert main(["replay", *args]) == 2
    err = capsys.readouterr().err
    assert f"heli2dof replay: error: {option} " in err and "would overwrite" in err, err
    assert victim.read_bytes() == before
