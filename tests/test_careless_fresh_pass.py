"""A fresh careless-user pass (session 9): what a person saw that was not so.

- a parameter file with ``control_rate_hz = 999.5`` ran at 999.5 Hz while the summary's
  rig line said "1000 Hz" (the rate printed with no decimals);
- ``validate pid.rrd --controller smc`` said nothing of the law the recording names;
- a sweep into another sweep's folder said it was resuming there, then refused it;
- ``calibrate --params rig.toml --out rig.toml`` wrote the fit over its own base;
- ``calibrate --lock yaw`` on a yaw-only log blamed a missing theta column.
"""

from __future__ import annotations

import pytest

from twin.cli.main import main


def test_the_summary_prints_the_rate_that_ran(tmp_path, capsys):
    assert main(["presets", "--show", "paper"]) == 0
    text = capsys.readouterr().out
    assert "control_rate_hz = 1000.0" in text
    rig = tmp_path / "rig.toml"
    rig.write_text(text.replace("control_rate_hz = 1000.0", "control_rate_hz = 999.5"))
    code = main(["simulate", "--params", str(rig), "--duration", "0.05", "--no-rrd"])
    out = capsys.readouterr().out
    assert code == 0
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("rig "))
    assert line.rstrip().endswith("999.5 Hz"), line


def test_validate_warns_when_the_law_is_not_the_logs(tmp_path, capsys):
    """``validate pid.rrd --controller smc`` compared two laws on two twins without a word
    about the law the recording names."""
    rrd = tmp_path / "pid.rrd"
    assert main(["simulate", "--controller", "pid", "--params", "quanser-heli", "--duration",
                 "2.5", "--rrd", str(rrd), "--quiet"]) in (0, 1)
    capsys.readouterr()
    assert main(["validate", str(rrd), "--params", "quanser-heli", "--controller", "smc"]) \
        in (0, 1)
    err = capsys.readouterr().err
    assert (f"heli2dof validate: warning: {rrd} was run by pid, and --controller is smc: the "
            "twin runs another law than the log's") in err
    assert main(["validate", str(rrd), "--params", "quanser-heli", "--controller", "pid"]) \
        in (0, 1)
    assert "warning" not in capsys.readouterr().err


def test_a_sweep_into_another_sweeps_folder_does_not_say_it_resumes(tmp_path, capsys):
    """``sweep`` into the folder of a sweep with other settings printed "sweep: resuming in
    DIR: 1 finished batches kept" and then "DIR holds another sweep"."""
    out = tmp_path / "sw"
    base = ["sweep", "--controller", "pid", "--duration", "0.2", "--out", str(out),
            "--no-plots", "--record-worst", "0"]
    assert main([*base, "-n", "2", "--quiet"]) == 0
    capsys.readouterr()
    assert main([*base, "-n", "3"]) == 2     # not --quiet: the resume line is said there
    err = capsys.readouterr().err
    assert "resuming" not in err, err
    assert f"heli2dof sweep: error: {out} holds another sweep (differs in n)" in err


def test_calibrate_does_not_write_over_its_base(tmp_path, capsys):
    """``calibrate LOG --params rig.toml --out rig.toml`` replaced the lab's base file with
    the fitted one: the base values of every fitted parameter lost."""
    import math

    from _support import cli_error

    assert main(["presets", "--show", "quanser-aero"]) == 0
    base = tmp_path / "rig.toml"
    base.write_text(capsys.readouterr().out)
    was = base.read_text()
    q = 2 * math.pi / 2048
    lines = ["time,pitch_voltage,pitch_angle"] + [
        f"{k / 500!r},0,{q * round(0.3 * math.exp(-k / 500) * math.cos(k / 100) / q)!r}"
        for k in range(1500)]
    log = tmp_path / "swing.csv"
    log.write_text("\n".join(lines) + "\n")
    line = cli_error(["calibrate", str(log), "--params", str(base), "--lock", "yaw",
                      "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle",
                      "--out", str(base)], capsys)
    assert line == (f"heli2dof calibrate: error: --out {base} would overwrite the --params "
                    f"file {base} (the base the fit starts from; its values would be lost): "
                    "write it elsewhere")
    assert base.read_text() == was


@pytest.mark.parametrize("lock, role, other", [("yaw", "psi", "pitch"),
                                               ("pitch", "theta", "yaw")])
def test_a_lock_of_the_only_mapped_axis_is_named(tmp_path, capsys, lock, role, other):
    """``calibrate yaw_pulse.csv --lock yaw --columns ...,psi=yaw_angle`` read "no measured
    angle: column for role 'theta' is missing"."""
    from _support import cli_error

    log = tmp_path / "one_axis.csv"
    log.write_text("time,v,angle\n" + "".join(f"{k / 500!r},0,{0.001 * k!r}\n"
                                              for k in range(1500)))
    volt = "Vy" if role == "psi" else "Vp"
    line = cli_error(["calibrate", str(log), "--params", "quanser-aero", "--lock", lock,
                      "--columns", f"time=time,{volt}=v,{role}=angle", "--score-only"],
                     capsys)
    assert line == (f"heli2dof calibrate: error: {log}: --lock {lock} clamps {lock}, whose "
                    f"angle is the only one --columns maps ({role}=angle): nothing measured "
                    f"is left to fit; a {lock}-only log is fitted with --lock {other} (or no "
                    "--lock, if the other axis was free)")
