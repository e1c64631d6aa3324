"""A second pass over the CLI as a new lab user meets it: the options a run cannot use are
refused before it starts (status 2, one line naming the option), not taken and ignored or
turned into an internal error."""

from __future__ import annotations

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
