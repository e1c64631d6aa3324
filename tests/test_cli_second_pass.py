"""A second pass over the CLI as a new lab user meets it: the options a run cannot use are
refused before it starts (status 2, one line naming the option), not taken and ignored or
turned into an internal error."""

from __future__ import annotations

from pathlib import Path

import pytest

from twin.cli.main import main


def _run(capsys, *args: str) -> tuple[int, str]:
    try:
        code = main(list(args))
    except SystemExit as exc:   # argparse's own exit
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("command", [
    ["simulate", "--duration", "0.01", "--no-rrd"],
    ["rig", "--duration", "0.01", "--listen", "udpin:127.0.0.1:0"],
    ["validate", "log.csv", "--params", "paper", "--controller", "lqr"],
])
def test_a_negative_seed_is_a_usage_error_naming_seed(capsys, command):
    code, err = _run(capsys, *command, "--seed", "-1")
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--seed" in lines[0] and "internal error" not in err, err


@pytest.mark.parametrize("option", [["--link-timeout", "3"], ["--max-latency-ms", "5"],
                                    ["--allow-remote"]])
def test_a_mavlink_option_on_sim_is_refused_not_ignored(capsys, tmp_path, option):
    code, err = _run(capsys, "simulate", "--duration", "0.01", "--rrd",
                     str(tmp_path / "x.rrd"), *option)
    assert code == 2, err
    assert option[0] in err and "sim:" in err, err
    assert not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize("option", [["--watchdog-ms", "nan"], ["--watchdog-ms", "-5"],
                                    ["--watchdog-ms", "0"], ["--duration", "nan"],
                                    ["--duration", "-1"]])
def test_rig_refuses_a_watchdog_or_duration_that_is_not_a_positive_number(capsys, option):
    """A NaN watchdog never trips (no elapsed time is > nan): the served rig would hold the
    last command for ever once its host went silent."""
    code, err = _run(capsys, "rig", "--listen", "udpin:127.0.0.1:0", *option)
    assert code == 2, err
    assert option[0] in err and "internal error" not in err, err


def test_replay_does_not_import_the_plugin_module_a_recording_names(tmp_path, capsys,
                                                                   monkeypatch):
    """A recording from elsewhere names its plugin law's import path; viewing or exporting
    it must not run that module (only replay --controller PATH, which the user types)."""
    import sys

    from twin.cli import replay as replay_cli

    site = tmp_path / "site"
    site.mkdir()
    marker = tmp_path / "ran"
    (site / "sidefx.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(site))
    rrd = tmp_path / "a.rrd"
    assert main(["simulate", "--duration", "0.05", "--rrd", str(rrd), "--quiet"]) == 0
    real = replay_cli._act

    def forged(args, recording):   # the file's metadata as a forger wrote it
        recording.meta["controller_plugin"] = "sidefx:Law"
        return real(args, recording)

    monkeypatch.setattr(replay_cli, "_act", forged)
    capsys.readouterr()
    code = main(["replay", str(rrd), "--export", str(tmp_path / "x.csv")])
    out = capsys.readouterr().out
    assert code == 0 and "plugin law sidefx:Law" in out, out
    assert not marker.exists() and "sidefx" not in sys.modules


def test_compare_does_not_import_the_plugin_module_a_recording_names(tmp_path, monkeypatch):
    """replay --compare labels and colours runs; a plugin law named by a recording from
    elsewhere is shown by its path and never imported (its module would run)."""
    import sys

    from twin.recording import compare, replay

    site = tmp_path / "site"
    site.mkdir()
    marker = tmp_path / "ran"
    (site / "sidefx2.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(site))
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    for rrd in (a, b):
        assert main(["simulate", "--duration", "0.05", "--rrd", str(rrd), "--quiet"]) == 0
    real = replay.load_recording

    def forged(path):   # the file's metadata as a forger wrote it
        rec = real(path)
        if Path(path) == b:
            rec.meta["controller_plugin"] = "sidefx2:Law"
        return rec

    monkeypatch.setattr(compare, "load_recording", forged)
    out = compare.write_comparison([a, b], tmp_path / "c.rrd")
    assert out.is_file()
    assert compare.run_label(forged(b)).startswith("sidefx2:Law · ")
    assert not marker.exists() and "sidefx2" not in sys.modules
