"""``heli2dof validate --report DIR``: report.md and the figures are written beside and
renamed when whole, so a write that fails midway (a full disk) keeps the earlier report.

Before, report.md was written with ``Path.write_text`` straight over the earlier one and the
figures with ``savefig`` straight over theirs: a failure midway left half a file.
"""

from __future__ import annotations

import errno
from pathlib import Path

import matplotlib.figure
import pytest

from twin.cli.main import main


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A 2.5 s PID run of the quanser-heli twin, recorded, and a whole validate report of it."""
    tmp = tmp_path_factory.mktemp("val")
    rrd = tmp / "pid.rrd"
    assert main(["simulate", "--controller", "pid", "--params", "quanser-heli",
                 "--duration", "2.5", "--rrd", str(rrd), "--quiet"]) in (0, 1)
    args = ["validate", str(rrd), "--params", "quanser-heli", "--controller", "pid",
            "--report", str(tmp / "rep")]
    assert main(args) == 0
    return args, tmp / "rep"


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()
            if p.suffix in (".md", ".png")}


def _fails_midway(error_on: str):
    """A writer that writes the first half of its data to ``path``, then fails (ENOSPC)."""
    def write(path, data) -> None:
        if not Path(path).name.endswith(error_on):
            return None
        raw = data.encode() if isinstance(data, str) else data
        Path(path).write_bytes(raw[: len(raw) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")
    return write


def _one_error(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_a_failed_report_md_keeps_the_earlier_one(report, capsys, monkeypatch):
    args, folder = report
    before = _contents(folder)
    assert "report.md" in before and "angles.png" in before
    fail = _fails_midway(".md")
    original = Path.write_text

    def write_text(self, data, *a, **k):
        fail(self, data)
        return original(self, data, *a, **k)

    monkeypatch.setattr(Path, "write_text", write_text)
    capsys.readouterr()
    assert main(args) == 2                              # an expected failure: a file
    line = _one_error(capsys)
    assert line.startswith("heli2dof validate: error: --report ") and "report.md" in line
    assert "No space left on device" in line
    assert _contents(folder)["report.md"] == before["report.md"]   # main: half of it
    assert not [p for p in folder.iterdir() if ".part" in p.name]   # nothing left over


def test_a_failed_figure_keeps_the_earlier_one(report, capsys, monkeypatch):
    args, folder = report
    before = _contents(folder)
    fail = _fails_midway(".png")
    original = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *a, **k):
        fail(fname, b"\x89PNG\r\n\x1a\n" + b"x" * 64)
        return original(self, fname, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    capsys.readouterr()
    assert main(args) == 2
    line = _one_error(capsys)
    assert line.startswith("heli2dof validate: error: --report ") and "figure" in line
    after = _contents(folder)
    assert after["angles.png"] == before["angles.png"]             # main: a torn file
    assert after["report.md"] == before["report.md"]
    assert not [p for p in folder.iterdir() if ".part" in p.name]
