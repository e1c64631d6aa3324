"""``write_output`` (every --summary, --report JSON, --map-out, --out of the CLI): a write
stopped by Ctrl-C or an encoding error leaves the earlier file as it was and no temporary
file beside it (before, only an OSError removed the ``.NAME.*.part`` file)."""

from __future__ import annotations

import os

import pytest

from twin.cli.parsing import write_output


@pytest.mark.parametrize("text, error", [("x" * 100_000, KeyboardInterrupt),
                                         ("half \ud800 text", UnicodeEncodeError)])
def test_an_interrupted_write_keeps_the_earlier_file(tmp_path, monkeypatch, text, error):
    out = tmp_path / "summary.json"
    out.write_text('{"earlier": true}\n')
    if error is KeyboardInterrupt:
        real = os.fdopen

        class Stopped:
            def __init__(self, fh):
                self.fh = fh

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.fh.close()

            def write(self, data):
                self.fh.write(data[: len(data) // 2])
                raise KeyboardInterrupt

        monkeypatch.setattr(os, "fdopen", lambda fd, mode: Stopped(real(fd, mode)))
    with pytest.raises(error):
        write_output(out, text, "--summary")
    assert out.read_text() == '{"earlier": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
