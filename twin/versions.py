"""The versions a result was made with: Python, heli2dof and the libraries that move figures.

Read from the installed distributions' metadata (nothing is imported), for reports and
summaries: a figure made on MuJoCo 4.0.1 and one made on 4.2.0 differ in their last digits,
and a calibration's fitted values can differ by more (docs/reproducing.md).
"""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path

__all__ = ["versions", "versions_line", "install_hint", "FIGURE_DISTRIBUTIONS"]

#: The distributions whose version can change a figure, in the order they are reported.
FIGURE_DISTRIBUTIONS = ("heli2dof", "mujoco", "numpy", "scipy", "numba", "rerun-sdk")


def versions() -> dict[str, str | None]:
    """``{"python": ..., "heli2dof": ..., "mujoco": ..., ...}``; ``None`` where a
    distribution is not installed."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in FIGURE_DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def versions_line() -> str:
    """The versions as one line of text: ``Python 3.11.7, heli2dof 0.1.0, mujoco 4.0.1, ...``."""
    v = versions()
    return ", ".join(f"{'Python' if k == 'python' else k} {val}" for k, val in v.items()
                     if val is not None)


def install_hint(extra: str) -> str:
    """The command that installs ``extra`` here: ``pip install "/path/to/clone[rl]"`` when
    heli2dof runs from a clone (``pip install "heli2dof[rl]"`` would look the name up on a
    package index instead), else ``pip install "heli2dof[rl]"``."""
    for root in (Path(__file__).resolve().parents[1], _installed_from()):
        pyproject = None if root is None else root / "pyproject.toml"
        if pyproject is not None and pyproject.is_file() \
                and 'name = "heli2dof"' in pyproject.read_text():
            return f'pip install "{root}[{extra}]"'
    return f'pip install "heli2dof[{extra}]"'


def _installed_from() -> Path | None:
    """The local folder a (non-editable) ``pip install /path/to/clone`` came from, from the
    distribution's ``direct_url.json`` (PEP 610); None for an index install."""
    import json
    from urllib.parse import unquote, urlparse

    # every distribution of the name on sys.path: a clone's root put on it (a tool run from
    # the clone) shows its build's heli2dof.egg-info first, which has no direct_url.json
    for dist in metadata.distributions(name="heli2dof"):
        text = dist.read_text("direct_url.json")
        if text:
            url = urlparse(json.loads(text).get("url", ""))
            return Path(unquote(url.path)) if url.scheme == "file" else None
    return None
