"""The default blueprint drawn by the rerun web viewer in a real browser (headless Chromium).

A short recording written by ``heli2dof simulate`` is served with ``rerun --serve-web`` on
127.0.0.1 and opened in headless Chromium (software WebGL) driven over the DevTools
protocol (``tools/viewer_screenshot.py``). Every panel of the default blueprint must then be
drawn: a plot holds coloured curves (an empty view shows only a grey grid or the viewer's
placeholder text), the 3D view shows the coloured rig, the results panel holds text.
Nothing is installed here: without a ``chromium`` on PATH the test skips (``.ci/run``
installs Debian's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _support import load_tool

from twin.cli.main import main as heli2dof
from twin.recording.blueprint import COLUMN_SHARES, GRID_COLUMNS, GRID_ROWS, LEFT_ROW_SHARES

pytestmark = [pytest.mark.browser, pytest.mark.network]

#: The viewer's chrome at 1600 x 1000, px: top bar, bottom time strip, a view's title bar.
TOP_BAR, TIME_STRIP, TITLE_BAR, MARGIN = 34, 30, 26, 10


@pytest.fixture(scope="module")
def tool():
    pytest.importorskip("websocket", reason="websocket-client (the test extra) drives Chromium")
    pytest.importorskip("PIL", reason="Pillow decodes the screenshot")
    mod = load_tool("viewer_screenshot")
    if mod.find_chromium() is None:
        pytest.skip("no chromium on PATH (apt-get install chromium); .ci/run installs it")
    return mod


def _panel_boxes(width: int, height: int) -> dict[str, tuple[int, int, int, int]]:
    """Plot areas (x0, y0, x1, y1) of every visible panel of the default blueprint."""
    top, bottom = TOP_BAR, height - TIME_STRIP
    split = round(width * COLUMN_SHARES[0] / sum(COLUMN_SHARES))
    mid = top + round((bottom - top) * LEFT_ROW_SHARES[0] / sum(LEFT_ROW_SHARES))
    boxes = {"rig": (0, top, split, mid), "results": (0, mid, split, bottom)}
    cell_w, cell_h = (width - split) / GRID_COLUMNS, (bottom - top) / GRID_ROWS
    names = ["pitch tracking", "yaw tracking", "pitch error", "yaw error", "z1/k_a",
             "rates", "pitch input", "yaw input"]
    for k, name in enumerate(names):
        r, c = divmod(k, GRID_COLUMNS)
        boxes[name] = (round(split + c * cell_w), round(top + r * cell_h),
                       round(split + (c + 1) * cell_w), round(top + (r + 1) * cell_h))
    return {name: (x0 + MARGIN, y0 + TITLE_BAR, x1 - MARGIN, y1 - MARGIN)
            for name, (x0, y0, x1, y1) in boxes.items()}


def _coloured(px: np.ndarray) -> int:
    """Pixels of a saturated colour (curves, the rig; not the grey grid, text or frame)."""
    return int(np.count_nonzero(px.max(axis=2) - px.min(axis=2) > 60))


def _dark(px: np.ndarray) -> int:
    """Pixels of dark text."""
    return int(np.count_nonzero(px.mean(axis=2) < 110))


def test_every_panel_of_the_default_blueprint_is_drawn(tool, tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    assert heli2dof(["simulate", "--duration", "1.0", "--rrd", str(rrd), "--quiet"]) == 0
    with tool.serve_web([rrd]) as url, tool.Chromium() as browser:
        png = tool.capture(url, browser=browser, timeout_s=240.0)
    shot = tmp_path / "viewer.png"
    shot.write_bytes(png)
    px = tool.pixels(png)
    assert px.shape[:2] == (tool.WINDOW[1], tool.WINDOW[0]), px.shape
    assert not tool.still_loading(px), f"the viewer had not caught up: {shot}"
    problems = []
    for name, (x0, y0, x1, y1) in _panel_boxes(px.shape[1], px.shape[0]).items():
        region = px[y0:y1, x0:x1]
        if name == "results":  # markdown: dark text on a light page
            ok = _dark(region) > 400
        else:  # curves or the rig in colour, on more than a few scattered pixels
            ok = _coloured(region) > 150
        if not ok:
            problems.append(f"{name} {x0, y0, x1, y1}: coloured {_coloured(region)}, "
                            f"dark {_dark(region)}")
    assert not problems, f"panels not drawn ({shot}): " + "; ".join(problems)


def test_a_blank_page_fails_the_panel_check(tool) -> None:
    """The check can fail: a white or grid-only picture has no coloured curves."""
    blank = np.full((tool.WINDOW[1], tool.WINDOW[0], 3), 255, dtype=np.int16)
    blank[::40, :, :] = 200  # a grey grid
    for name, (x0, y0, x1, y1) in _panel_boxes(blank.shape[1], blank.shape[0]).items():
        region = blank[y0:y1, x0:x1]
        assert _coloured(region) == 0 and _dark(region) == 0, name
