"""The CLI as a careless user and a process manager meet it: one-line errors, safe stops.

Every case runs the installed ``heli2dof`` entry point in its own process, as a user
would. The cases of a table run two at a time (each process spends most of its time
importing MuJoCo and rerun; one per case at once was a load spike on two cores).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from twin.cli.main import build_parser
from twin.cli.presets import preset_toml
from twin.plant.params import PRESETS, load_params
from twin.recording.replay import load_recording, rerun_executable
from twin.run.pacing import WallClockPacer

HELI2DOF = shutil.which("heli2dof") or str(Path(sys.executable).with_name("heli2dof"))
ENV = {**os.environ, "RERUN_ANALYTICS": "0"}


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([HELI2DOF, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, **kw)


#: CLI processes a table of cases runs at once: a process per case at the same time (16)
#: was a load spike on a 2-core machine that slowed every other test.
AT_ONCE = 2


def _run_cases(argv: dict[str, list[str]], cwd: Path) -> dict[str, tuple[int, str, str]]:
    """Each case's (exit status, stdout, stderr), :data:`AT_ONCE` processes at a time."""
    def one(args: list[str]) -> tuple[int, str, str]:
        proc = _cli(*args, cwd=cwd)
        try:
            out, err = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        return proc.returncode, out, err

    with ThreadPoolExecutor(max_workers=AT_ONCE) as pool:
        running = {name: pool.submit(one, args) for name, args in argv.items()}
        return {name: future.result() for name, future in running.items()}


def _toml(tmp: Path, name: str, edit) -> str:
    path = tmp / f"{name}.toml"
    path.write_text(edit(preset_toml(PRESETS["paper"])))
    return str(path)


def _replace_line(key: str, line: str):
    return lambda text: "\n".join(line if ln.startswith(f"{key} =") else ln
                                  for ln in text.splitlines()) + "\n"


def _silent_udp_port() -> tuple[socket.socket, int]:
    """A bound UDP socket that never answers (a rig that is off)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock, sock.getsockname()[1]


def _careless_cases(t: Path, network: bool = False) -> dict[str, tuple[list[str], str]]:
    """Case name -> (arguments, what the error line must name). With ``network``, only the
    cases that need a loopback socket (their sockets are closed by the caller:
    ``_careless_cases.sockets``); without, only the others, which open none."""
    afile = t / "a_file"
    afile.write_text("not a folder\n")
    garbage = t / "garbage.rrd"
    garbage.write_bytes(b"not an rrd\n" * 20)
    key = t / "key.txt"
    key.write_text("0" * 64 + "\n")
    _careless_cases.sockets = []
    quiet = ["--no-rrd", "--quiet"]
    if network:
        silent, silent_port = _silent_udp_port()
        taken = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        taken_port = str(taken.getsockname()[1])
        _careless_cases.sockets = [silent, taken]
        return {
            "no rig answering": (["simulate", "--rig", f"udpout:127.0.0.1:{silent_port}",
                                  "--rrd", str(t / "norig.rrd"), "--quiet"], str(silent_port)),
            "web port taken": (["replay", str(garbage), "--web", "--web-port", taken_port],
                               taken_port),
        }
    # a lab's plugin laws (``t`` is on sys.path for the in-process cases)
    shutil.copy(Path(__file__).resolve().parent.parent / "docs" / "examples" / "pd_plugin.py",
                t / "careless_laws.py")
    with (t / "careless_laws.py").open("a") as fh:
        fh.write("\n\nclass NotALaw:\n    def reset(self):\n        pass\n\n\n"
                 "class BadGains(LabPD):\n    gains_class = dict\n")
    (t / "careless_broken.py").write_text("raise RuntimeError('half-written module')\n")
    cl_log = t / "closed_loop.csv"   # 12 s at 300 Hz: not whole 1 kHz physics steps
    cl_log.write_text("t,vp,th,ref\n" + "".join(
        f"{k / 300},{1.0 if k > 30 else 0.0},{0.0001 * k},{0.1 if k > 30 else 0.0}\n"
        for k in range(3600)))
    return {
        "preset typo": (["simulate", "--params", "papr", *quiet], "papr"),
        "validate over its log": (["validate", str(cl_log), "--params", "paper",
                                   "--controller", "pid", "--rrd", str(cl_log)], "--rrd"),
        "summary over the recording": (["simulate", "--duration", "0.1", "--quiet", "--rrd",
                                        str(t / "same.rrd"), "--summary",
                                        str(t / "same.rrd")], "--summary"),
        "nominal typo": (["simulate", "--nominal", "papr", *quiet], "--nominal"),
        "TOML syntax": (["simulate", "--params", _toml(t, "syntax", lambda s: s + "[plant\n"),
                         *quiet], "not valid TOML"),
        "TOML bad value": (["simulate", "--params",
                            _toml(t, "kappa", _replace_line("kappa", "kappa = -1.0")), *quiet],
                           "kappa"),
        "TOML wrong type": (["simulate", "--params",
                             _toml(t, "type", _replace_line("Jp", 'Jp = "heavy"')), *quiet],
                            "Jp"),
        "TOML unknown key": (["simulate", "--params",
                              _toml(t, "unknown", _replace_line("Jp", "Jq = 0.02")), *quiet],
                             "Jq"),
        "TOML missing field": (["simulate", "--params",
                                _toml(t, "missing", _replace_line("Jp", "")), *quiet], "Jp"),
        "TOML nan": (["simulate", "--params", _toml(t, "nan", _replace_line("Jp", "Jp = nan")),
                      *quiet], "finite"),
        "TOML file missing": (["simulate", "--params", str(t / "none.toml"), *quiet],
                              "none.toml"),
        "k_a zero": (["simulate", "--k-a", "0", "0", *quiet], "--k-a"),
        "k_a beyond pi/2": (["simulate", "--k-a", "1.6", "0.1", *quiet], "--k-a"),
        "k_a on smc": (["simulate", "--controller", "smc", "--k-a", "0.1", "0.1", *quiet],
                       "no gain k_a"),
        "duration nan": (["simulate", "--duration", "nan", *quiet], "--duration"),
        "duration inf": (["simulate", "--duration", "inf", *quiet], "--duration"),
        "duration -1": (["simulate", "--duration", "-1", *quiet], "--duration"),
        "duration 0": (["simulate", "--duration", "0", *quiet], "--duration"),
        # a tracking run streams its log (bounded memory); an open-loop one keeps its arrays
        "duration beyond memory": (["simulate", "--controller", "excitation", "--duration",
                                    "1e9", *quiet], "GiB"),
        "duration beyond disk": (["simulate", "--duration", "1e9", "--quiet", "--rrd",
                                  str(t / "huge.rrd")], "disk: needs"),
        "option typo": (["simulate", "--durration", "1", *quiet], "--durration"),
        "rig URI": (["simulate", "--rig", "foo:bar", *quiet], "foo:bar"),
        "rig URI option": (["simulate", "--rig", "udpout:127.0.0.1:9?speed=1", *quiet],
                           "speed"),
        "quanser rig typo": (["simulate", "--rig", "quanser:aeroo@0", *quiet], "aeroo"),
        "quanser URI option": (["simulate", "--rig", "quanser:aero@0?speed=1", *quiet],
                               "speed"),
        "quanser map missing": (["simulate", "--rig", f"quanser:aero@0?map={t / 'no.toml'}",
                                 *quiet], "no.toml"),
        **({"quanser without the SDK": (["simulate", "--rig", "quanser:aero@0", *quiet],
                                        "quanser.hardware")}
           if importlib.util.find_spec("quanser") is None else {}),
        "check-rig URI typo": (["check-rig", "quanser:aeroo@0", "--yes"], "aeroo"),
        "summary unwritable": (["simulate", "--summary", str(afile / "s.json"), *quiet],
                               "--summary"),
        "rrd unwritable": (["simulate", "--rrd", str(afile / "r.rrd"), "--quiet"], "--rrd"),
        "rrd is a folder": (["simulate", "--rrd", str(t), "--quiet"], "--rrd"),
        "rrd and no-rrd": (["simulate", "--rrd", str(t / "x.rrd"), *quiet], "--no-rrd"),
        "key with sim:": (["simulate", "--signing-key-file", str(key), *quiet],
                          "--signing-key-file"),
        "realtime on a MAVLink rig": (["simulate", "--realtime", "--rig",
                                       "udpout:127.0.0.1:9", *quiet], "--realtime"),
        "flush interval": (["simulate", "--flush-interval", "0", *quiet], "--flush-interval"),
        "rig preset typo": (["rig", "--params", "papr", "--duration", "1"], "papr"),
        "replay missing": (["replay", str(t / "none.rrd")], "none.rrd"),
        "replay garbage": (["replay", str(garbage), "--export", str(t / "g.csv")],
                           "garbage.rrd"),
        "replay export unwritable": (["replay", str(garbage), "--export",
                                      str(afile / "x.csv")], "--export"),
        "replay a folder": (["replay", str(t)], "is a folder"),
        "replay export format": (["replay", str(garbage), "--export", str(t / "x.txt")],
                                 "--export"),
        "web port out of range": (["replay", str(garbage), "--web", "--grpc-port", "70000"],
                                  "--grpc-port"),
        "presets typo": (["presets", "--show", "papr"], "papr"),
        "plugin module missing": (["simulate", "--controller", "nosuch_lab.laws:PD", *quiet],
                                  "nosuch_lab.laws:PD"),
        "plugin module raises": (["simulate", "--controller", "careless_broken:PD", *quiet],
                                 "half-written module"),
        "plugin class missing": (["simulate", "--controller", "careless_laws:LabDP", *quiet],
                                 "careless_laws:LabDP"),
        "plugin not a law": (["simulate", "--controller", "careless_laws:NotALaw", *quiet],
                             "compute"),
        "plugin gains not a dataclass": (["simulate", "--controller", "careless_laws:BadGains",
                                          *quiet], "gains_class"),
        "plugin gain typo": (["simulate", "--controller", "careless_laws:LabPD", "--gain",
                              "kq=1", *quiet], "kq"),
        "plugin gain shape": (["simulate", "--controller", "careless_laws:LabPD", "--gain",
                               "kp=[1,2,3]", *quiet], "kp"),
        "plugin name typo": (["simulate", "--controller", "lab-pdd", *quiet], "lab-pdd"),
        "plugin in replay": (["replay", str(garbage), "--controller", "nosuch_lab:PD"],
                             "nosuch_lab"),
        "plugin in sweep": (["sweep", "--controller", "careless_laws:NotALaw", "--n", "2"],
                            "careless_laws:NotALaw"),
        "sweep law without a batch": (["sweep", "--controller", "excitation", "--n", "2"],
                                      "excitation"),
        # every output is checked before the work (a fit, a study) starts
        **{f"calibrate {opt} unwritable": (
            ["calibrate", str(_step_csv(t)), "--params", "paper", "--lock", "yaw", "--columns",
             "time=time,Vp=pitch_voltage,theta=pitch_angle", "--quiet", "--out",
             str(t / "fit.toml"), *extra], opt)
           for opt, extra in (("--out", ["--out", str(afile / "x.toml")]),
                              ("--summary", ["--summary", str(afile / "s.json")]),
                              ("--report", ["--report", str(afile / "report")]))},
        "tune out unwritable": (["tune", "--controller", "pid", "--trials", "1", "--out",
                                 str(afile / "tune")], "--out"),
        "validate log missing": (["validate", str(t / "none.csv"), "--params", "paper",
                                  "--controller", "pid"], "none.csv"),
        "validate no references": (["validate", str(cl_log), "--params", "paper",
                                    "--controller", "pid", "--columns",
                                    "time=t,Vp=vp,theta=th"], "pitch_ref"),
        "validate reference column typo": (["validate", str(cl_log), "--params", "paper",
                                            "--controller", "pid", "--columns",
                                            "time=t,Vp=vp,theta=th,pitch_ref=rf"], "'rf'"),
        "validate rate": (["validate", str(cl_log), "--params", "paper", "--controller",
                           "pid", "--columns", "time=t,Vp=vp,theta=th,pitch_ref=ref"],
                          "whole number"),
        "validate plugin missing": (["validate", str(cl_log), "--params", "paper",
                                     "--controller", "nosuch_lab:PD"], "nosuch_lab"),
        "validate plugin gain": (["validate", str(cl_log), "--params", "paper", "--controller",
                                  "careless_laws:LabPD", "--gain", "kq=1", "--columns",
                                  "time=t,Vp=vp,theta=th,pitch_ref=ref"], "kq"),
    }


def _step_csv(t: Path) -> Path:
    """A 5 s pitch step log (CSV, SI units), long enough for the base's time constant."""
    path = t / "step.csv"
    if not path.exists():
        time_s = np.arange(0.0, 5.0, 0.001)
        volts = np.where(time_s > 0.5, 5.0, 0.0)
        theta = -0.7 + 0.1 * (1.0 - np.exp(-np.maximum(time_s - 0.5, 0.0)))
        np.savetxt(path, np.c_[time_s, volts, theta], delimiter=",", comments="",
                   header="time,pitch_voltage,pitch_angle")
    return path
#: The careless inputs a user met first, run through the installed entry point in their
#: own processes; the others of :func:`_careless_cases` run in-process through ``main``.
IN_SUBPROCESS = ("preset typo", "TOML syntax", "TOML bad value", "TOML wrong type",
                 "TOML unknown key", "k_a zero", "duration nan", "duration inf", "duration -1",
                 "duration 0", "rig URI", "summary unwritable",
                 "rrd unwritable", "rig preset typo", "key with sim:", "replay missing")


def _check(cases, outputs) -> list[str]:
    """Each case: exit status 2, no traceback, stderr ends in exactly one
    ``heli2dof <command>: error: ...`` line that names the culprit, and nothing ran."""
    failures = []
    for name, (code, out, err) in outputs.items():
        args, culprit = cases[name]
        lines = [ln for ln in err.splitlines() if ln.strip()]
        prefix = f"heli2dof {args[0]}: error: "
        ok = (code == 2 and "Traceback" not in err and lines and lines[-1].startswith(prefix)
              and culprit in lines[-1] and sum("error:" in ln for ln in lines) == 1
              and "RMS error" not in out)  # nothing ran: no summary
        if not ok:
            failures.append(f"{name}: status {code}\n  stdout: {out[-300:]}\n  stderr: {err}")
    return failures


def test_careless_inputs_through_the_entry_point_get_one_error_line_and_status_2(tmp_path):
    cases = _careless_cases(tmp_path)
    try:
        outputs = _run_cases({name: cases[name][0] for name in IN_SUBPROCESS}, tmp_path)
    finally:
        for sock in _careless_cases.sockets:
            sock.close()
    failures = _check(cases, outputs)
    assert not failures, "\n".join(failures)
    # what the argument checks left behind: nothing at the unwritable paths
    assert (tmp_path / "a_file").read_text() == "not a folder\n"


@pytest.mark.network
def test_careless_inputs_on_sockets_get_one_error_line_and_status_2(tmp_path):
    cases = _careless_cases(tmp_path, network=True)
    try:
        outputs = _run_cases({name: args for name, (args, _) in cases.items()}, tmp_path)
    finally:
        for sock in _careless_cases.sockets:
            sock.close()
    failures = _check(cases, outputs)
    assert not failures, "\n".join(failures)
    # the run whose rig never answered left a recording with its stop record
    left = load_recording(tmp_path / "norig.rrd")
    assert left.n == 0 and "did not start" in left.outcome["stop_reason"]
    port = cases["no rig answering"][1]
    assert port in left.outcome["stop_reason"]


def test_more_careless_inputs_get_one_error_line_and_status_2(tmp_path, capsys, monkeypatch):
    from twin.cli.main import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))   # the plugin cases' modules
    cases = _careless_cases(tmp_path)
    outputs = {}
    try:
        for name, (args, _) in cases.items():
            if name in IN_SUBPROCESS:
                continue
            try:
                code = main(args)
            except SystemExit as exc:   # argparse's own exit
                code = exc.code
            outputs[name] = (code, *capsys.readouterr())
    finally:
        for sock in _careless_cases.sockets:
            sock.close()
    failures = _check(cases, outputs)
    assert not failures, "\n".join(failures)
    assert not (tmp_path / "x.rrd").exists()


def _wait_for_size(path: Path, size: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.stat().st_size > size:
            return
        time.sleep(0.02)
    raise AssertionError(f"{path} never grew past {size} bytes: {proc.communicate()}")


def test_sigterm_and_sighup_stop_like_ctrl_c(tmp_path):
    """A process manager's SIGTERM (and a closed terminal's SIGHUP): the summary is printed
    and written, the recording passes ``rerun rrd verify`` and holds every step up to the
    stop, and the status is 128 + the signal's number."""
    procs = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        rrd, summary = tmp_path / f"{sig.name}.rrd", tmp_path / f"{sig.name}.json"
        # 120 s: a run planned longer is recorded without a footer (recorder.FOOTER_MAX_S)
        procs[sig] = (_cli("simulate", "--duration", "120", "--rrd", str(rrd), "--summary",
                           str(summary), "--quiet"), rrd, summary)
    for sig, (proc, rrd, _) in procs.items():
        _wait_for_size(rrd, 300_000, proc)   # a few chunks are in
        proc.send_signal(sig)
    for sig, (proc, rrd, summary) in procs.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 128 + sig, out + err
        assert "Traceback" not in err
        assert f"interrupted ({sig.name})" in out
        verify = subprocess.run([rerun_executable(), "rrd", "verify", str(rrd)],
                                capture_output=True, text=True, timeout=60, check=False)
        assert verify.returncode == 0, verify.stdout + verify.stderr
        rec = load_recording(rrd)
        import json

        written = json.loads(summary.read_text())
        assert written["stop_signal"] == sig.name and written["stop_reason"] == "interrupted"
        counts = (rec.n, written["steps"], (rec.outcome or {}).get("steps"))
        assert 0 < counts[0] == counts[1] == counts[2] < 120_000, (
            f"{sig.name}: rows, summary steps, recorded outcome steps {counts}; {err[-2000:]}")
        np.testing.assert_array_equal(rec.steps, np.arange(rec.n))


def test_sigkill_at_realtime_loses_at_most_about_a_second(tmp_path):
    """SIGKILL (an OOM kill, a power cut) of a --realtime run: the unfinished file still
    yields, through ``heli2dof replay``, at least (elapsed - 1 s) of steps, elapsed counted
    from the first rows on disk."""
    rrd = tmp_path / "killed.rrd"
    proc = _cli("simulate", "--realtime", "--duration", "60", "--rrd", str(rrd), "--quiet")
    # the file holds the blueprint and the static rig (under 100 kB) before the first step;
    # start the clock once rows arrive (they cover at least the first flush interval)
    _wait_for_size(rrd, 150_000, proc)
    t0 = time.monotonic()
    time.sleep(2.5)
    proc.kill()
    elapsed = time.monotonic() - t0
    proc.communicate(timeout=30)
    csv = tmp_path / "killed.csv"
    replay = subprocess.run([HELI2DOF, "replay", str(rrd), "--export", str(csv)],
                            capture_output=True, text=True, env=ENV, timeout=120, check=False)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "unfinished recording" in replay.stderr and "Traceback" not in replay.stderr
    rows = csv.read_text().count("\n") - 1
    period = load_params("paper").control_period
    assert rows * period >= elapsed - 1.0, (rows, elapsed)
    assert rows * period <= elapsed + 0.6   # wall-clock pace (rows before t0: < 0.6 s)


def test_pacer_holds_each_sample_until_its_rig_time_and_does_not_burst():
    class FakeRig:
        period = 0.001

        def __init__(self):
            self.t, self.opened = 0.0, False

        def open(self):
            self.opened = True

        def read(self):
            sample = argparse.Namespace(t=self.t)
            self.t += self.period
            return sample

    now = [100.0]
    sleeps = []

    def sleep(s):
        sleeps.append(s)
        now[0] += s

    pacer = WallClockPacer(FakeRig(), clock=lambda: now[0], sleep=sleep)
    pacer.open()
    assert pacer.opened and pacer.period == 0.001   # the rest is the wrapped rig's
    for _ in range(5):
        pacer.read()
    assert now[0] == pytest.approx(100.004) and len(sleeps) == 4
    now[0] += 1.0   # the machine stalled for a second: re-anchor, no burst of catch-up
    pacer.read()
    assert pacer.late == 1
    pacer.read()
    assert sleeps[-1] == pytest.approx(0.001)


def test_every_option_has_help_and_shows_its_default():
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, sub in [("heli2dof", parser), *subs.choices.items()]:
        text = sub.format_help()
        assert "``" not in text and "::" not in text, name   # plain text, not rST
        for action in sub._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            flag = action.option_strings[-1]
            if not action.help:
                missing.append(f"{name} {flag}: no help")
            elif (action.default not in (None, False, argparse.SUPPRESS)
                  and "default" not in sub._get_formatter()._get_help_string(action)):
                missing.append(f"{name} {flag}: default {action.default!r} not shown")
    assert not missing, missing


def test_presets_show_prints_a_template_that_params_reads_back(tmp_path, capsys):
    from twin.cli.main import main

    for name, params in PRESETS.items():
        assert main(["presets", "--show", name]) == 0
        path = tmp_path / f"{name}.toml"
        path.write_text(capsys.readouterr().out)
        assert load_params(path) == params
    assert main(["presets"]) == 0
    listing = capsys.readouterr().out
    for name, params in PRESETS.items():
        assert name in listing and params.source in listing


def test_version_and_the_debug_traceback(tmp_path, capsys):
    from twin.cli.main import main

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and "heli2dof" in capsys.readouterr().out
    assert main(["--debug", "simulate", "--params", "papr", "--no-rrd"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith(
        "heli2dof simulate: error:")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.network
def test_replay_web_prints_its_url_once_served_and_sigterm_frees_its_ports(tmp_path):
    rrd = tmp_path / "run.rrd"
    done = subprocess.run([HELI2DOF, "simulate", "--duration", "0.2", "--rrd", str(rrd),
                           "--quiet"], capture_output=True, text=True, env=ENV, timeout=120,
                          check=False)
    assert done.returncode == 0, done.stderr
    web, grpc = _free_port(), _free_port()
    proc = _cli("replay", str(rrd), "--web", "--web-port", str(web), "--grpc-port", str(grpc))
    try:
        line = ""
        deadline = time.monotonic() + 90
        while "serving the web viewer" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.communicate()
        assert f"http://127.0.0.1:{web}/" in line
        with socket.create_connection(("127.0.0.1", web), timeout=5):
            pass   # it answers: the URL was printed after the server was up
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in err
    assert " INFO " not in err   # rerun's INFO logs are quiet without -v
    for port in (web, grpc):   # the viewer's server is gone with its ports
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind(("127.0.0.1", port))
