"""Mutation check of the safety-critical code: mutmut over the modules that keep the motors
safe, each mutant run with the tests that cover it, a score per module.

``mutmut`` (the ``mutation`` extra) copies the package into ``mutants/``, writes every
mutant of a function beside the original behind a trampoline, runs the selected tests once
to learn which tests reach which function, and then runs each mutant with only those
tests. This script does it in a scratch copy of the tree (the working tree is never
touched), for the targets below or a subset of them, and prints per module: mutants,
killed, survived, timeouts, no tests, and the score ``killed / (mutants - skipped)``
(timeouts count as killed, as mutmut's own badge counts them).

It does not run in CI (about an hour on 2 cores for every target). The last score, the
command and the date are in ``docs/safety_tests.md``, with every surviving mutant judged
equivalent and why.

Examples
--------
::

    pip install -e ".[test,mutation]"
    nice python tools/mutation_check.py                      # every target
    nice python tools/mutation_check.py safety metrics       # a subset
    python tools/mutation_check.py --list                    # the targets and their tests

The compiled ANNIBOCC kernel (``controllers/_annibocc_kernel.py``) is not a target: numba
cannot compile mutmut's trampolines. Its barrier checks are held by the planted-bug tests
of ``tests/test_safety_promises.py`` instead (docs/safety_tests.md).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Target:
    """One module (or the named functions of one) and the tests that should kill its
    mutants."""

    path: str                          #: source file, relative to the repository
    functions: tuple[str, ...] = ()    #: mutmut name patterns inside it; () = every function
    tests: tuple[str, ...] = ()        #: test files that hold it
    why: str = ""

    @property
    def module(self) -> str:
        return self.path.removesuffix(".py").replace("/", ".")

    def globs(self) -> list[str]:
        """mutmut mutant-name patterns of this target."""
        if not self.functions:
            return [f"{self.module}.*"]
        return [f"{self.module}.{f}__mutmut_*" for f in self.functions]


#: Class methods are named ``xǁClassǁmethod`` by mutmut, functions ``x_function``.
_M = "x\u01c1"
TARGETS: dict[str, Target] = {
    "safety": Target(
        "twin/hal/safety.py",
        tests=("tests/test_safety_promises.py", "tests/test_hal_safety.py"),
        why="the safety layer: arming, clamp, NaN, envelope, host watchdog"),
    "metrics": Target(
        "twin/run/metrics.py",
        tests=("tests/test_safety_promises.py", "tests/test_run_loop.py",
               "tests/test_run_outcome.py"),
        why="per-axis figures of merit, breach counts and the run's named outcome"),
    "outcomes": Target(
        "twin/run/loop.py", functions=("x_summarize", "x__safe_stop", "x_run_closed_loop"),
        tests=("tests/test_safety_promises.py", "tests/test_run_loop.py",
               "tests/test_hal_safety.py", "tests/test_run_outcome.py"),
        why="how a run ends and what its summary says"),
    "barrier": Target(
        "controllers/blf.py",
        tests=("tests/test_safety_promises.py", "tests/test_controllers_blf_rbf.py",
               "tests/test_controllers_annibocc.py"),
        why="the barrier's constraint check before it divides"),
    "host-link": Target(
        "twin/hal/mavlink/host.py",
        functions=(f"{_M}MavlinkRig\u01c1_check_stopped", f"{_M}MavlinkRig\u01c1_handle",
                   f"{_M}MavlinkRig\u01c1write"),
        tests=("tests/test_safety_promises.py", "tests/test_safety_wire.py"),
        why="the host stops on every rig stop, pins its rig, never sends a NaN"),
    "wire": Target(
        "twin/hal/mavlink/codec.py", functions=(f"{_M}Framer\u01c1hil_actuator_controls",),
        tests=("tests/test_safety_wire.py", "tests/test_mavlink_wire.py"),
        why="the codec refuses non-finite commands"),
    "session": Target(
        "twin/hal/mavlink/server.py",
        functions=(f"{_M}RigServer\u01c1_on_command",
                   f"{_M}RigServer\u01c1_open_session", f"{_M}RigServer\u01c1_end_session",
                   f"{_M}RigServer\u01c1_on_actuators", f"{_M}RigServer\u01c1_decode_volts",
                   f"{_M}RigServer\u01c1housekeeping", f"{_M}RigServer\u01c1_handle"),
        tests=("tests/test_safety_wire.py", "tests/test_mavlink_session.py",
               "tests/test_mavlink_robustness.py", "tests/test_mavlink_owner_loss.py"),
        why="the rig's sessions, owner loss, watchdog and command refusal"),
    "ownership": Target(
        "twin/hal/mavlink/session.py",
        functions=("x_session_nonce", f"{_M}Session\u01c1owns"),
        tests=("tests/test_safety_wire.py", "tests/test_mavlink_session.py"),
        why="the session nonce's range and who owns the session"),
}

#: Real-time runs whose host must keep up with a 1 kHz rig: under the tracing of mutmut's
#: first (stats) run they trip the rig's watchdog and fail, which stops mutmut. Their
#: functions keep the other tests.
_DESELECT = ("tests/test_run_outcome.py::test_rig_reports_a_sensor_fault_in_every_later_sample",)
#: Copied beside the package into the scratch tree (the tests read them).
_ALSO_COPY = ("models", "tools", "docs/examples")
_STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests",
           34: "skipped", 36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout",
           255: "timeout", None: "not checked"}


def _scratch_tree(dest: Path) -> None:
    """The tracked files of the working tree (as they are on disk) under ``dest``."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _config(targets: list[Target]) -> str:
    """The ``[tool.mutmut]`` section for ``targets``."""
    tests = sorted({t for tg in targets for t in tg.tests if (ROOT / t).exists()})
    tests += [f"--deselect={t}" for t in _DESELECT if t.split("::")[0] in tests]
    only = sorted({tg.path for tg in targets})
    # network tests are selected by file; -p no:randomly etc. are not installed
    return "\n".join([
        "", "[tool.mutmut]",
        'source_paths = ["twin", "controllers"]',
        f"only_mutate = {json.dumps(only)}",
        f"also_copy = {json.dumps(list(_ALSO_COPY))}",
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}",
        'pytest_add_cli_args = ["-p", "no:cacheprovider", "-x", "-q"]',
        # log lines: their text is not behaviour (the messages a user reads in an error
        # are asserted by the tests and stay mutated)
        r"""do_not_mutate_patterns = ['\blog\.(debug|info|warning|error|exception)\(']""",
        "use_git_change_detection = false",
        ""])


def _results(work: Path, targets: dict[str, Target]) -> dict[str, dict]:
    """Per target: counts by status and the surviving mutants' names."""
    out: dict[str, dict] = {}
    for name, tg in targets.items():
        meta = work / "mutants" / (tg.path + ".meta")
        codes = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
        wanted = {k: v for k, v in codes.items() if _matches(k, tg)}
        counts: dict[str, int] = {}
        for code in wanted.values():
            st = _STATUS.get(code, "suspicious")
            counts[st] = counts.get(st, 0) + 1
        tested = len(wanted) - counts.get("skipped", 0)
        killed = counts.get("killed", 0) + counts.get("timeout", 0)
        out[name] = {"path": tg.path, "mutants": len(wanted), "counts": counts,
                     "score": killed / tested if tested else None,
                     "survived": sorted(k for k, v in wanted.items()
                                        if _STATUS.get(v, "suspicious") not in
                                        ("killed", "timeout", "skipped"))}
    return out


def _narrowed(tg: Target, names: list[str]) -> Target | None:
    """``tg`` restricted to its functions whose name contains one of ``names``."""
    from dataclasses import replace

    if not tg.functions:
        return tg if any(n in tg.module for n in names) else None
    keep = tuple(f for f in tg.functions if any(n in f for n in names))
    return replace(tg, functions=keep) if keep else None


def _matches(key: str, tg: Target) -> bool:
    from fnmatch import fnmatchcase

    return any(fnmatchcase(key, g) for g in tg.globs())


def _diff(work: Path, env: dict, mutant: str) -> str:
    r = subprocess.run([sys.executable, "-m", "mutmut", "show", mutant], cwd=work, env=env,
                       capture_output=True, text=True)
    return r.stdout.strip()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("targets", nargs="*", metavar="TARGET",
                   help=f"targets to check (default all): {', '.join(TARGETS)}")
    p.add_argument("--list", action="store_true", help="list the targets and exit")
    p.add_argument("--max-children", type=int, default=max(1, (os.cpu_count() or 2) - 1),
                   help="mutants tested in parallel (default: cores - 1)")
    p.add_argument("--keep", type=Path, default=None,
                   help="work in this folder and keep it (mutmut resumes there)")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    p.add_argument("--show", action="store_true", help="print each survivor's diff")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="only the functions whose name contains one of these (a short run)")
    args = p.parse_args(argv)
    if args.list:
        for name, tg in TARGETS.items():
            what = ", ".join(tg.functions) or "every function"
            print(f"{name:10s} {tg.path} ({what}): {tg.why}\n{'':10s} tests: "
                  f"{' '.join(tg.tests)}")
        return 0
    unknown = [t for t in args.targets if t not in TARGETS]
    if unknown:
        p.error(f"unknown target(s) {', '.join(unknown)}; choose from {', '.join(TARGETS)}")
    try:
        import mutmut  # noqa: F401
    except ImportError:
        print("mutation_check: needs mutmut: pip install -e '.[mutation]'", file=sys.stderr)
        return 2
    chosen = {n: TARGETS[n] for n in (args.targets or TARGETS)}
    if args.only:
        chosen = {n: _narrowed(tg, args.only) for n, tg in chosen.items()}
        chosen = {n: tg for n, tg in chosen.items() if tg is not None}
        if not chosen:
            p.error(f"--only {' '.join(args.only)} names no function of the targets")
    work = args.keep or Path(tempfile.mkdtemp(prefix="heli2dof-mutation-"))
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "pyproject.toml").exists():
        _scratch_tree(work)
        with open(work / "pyproject.toml", "a") as f:
            f.write(_config(list(chosen.values())))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # mutants/ first
    env["NUMBA_CACHE_DIR"] = str(work / ".numba")
    globs = [g for tg in chosen.values() for g in tg.globs()]
    t0 = time.time()
    print(f"mutation_check: mutmut in {work} on {', '.join(chosen)}", flush=True)
    run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children",
                          str(args.max_children), *globs], cwd=work, env=env)
    wall = time.time() - t0
    res = _results(work, chosen)
    print(f"\n{'target':10s} {'module':28s} {'mutants':>7s} {'killed':>6s} {'surv.':>5s} "
          f"{'t/o':>4s} {'none':>4s} {'score':>6s}")
    total = killed = 0
    for name, r in res.items():
        c = r["counts"]
        score = "-" if r["score"] is None else f"{100 * r['score']:.1f}%"
        print(f"{name:10s} {r['path']:28s} {r['mutants']:7d} {c.get('killed', 0):6d} "
              f"{c.get('survived', 0):5d} {c.get('timeout', 0):4d} "
              f"{c.get('no tests', 0):4d} {score:>6s}")
        total += r["mutants"] - c.get("skipped", 0)
        killed += c.get("killed", 0) + c.get("timeout", 0)
    print(f"{'all':10s} {'':28s} {total:7d} {killed:6d} "
          f"{'':5s} {'':4s} {'':4s} {100 * killed / max(total, 1):5.1f}%")
    print(f"wall time {wall / 60:.1f} min; mutmut exit code {run.returncode}")
    for name, r in res.items():
        for m in r["survived"]:
            print(f"\nsurvived ({name}): {m}")
            if args.show:
                print(_diff(work, env, m))
    if args.json is not None:
        args.json.write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "wall_s": wall,
                                         "targets": res}, indent=2))
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if all(not r["survived"] for r in res.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
