"""Location of the packaged MJCF model (source checkout or installed wheel)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["model_path"]


def model_path() -> Path:
    """Path of ``models/heli2dof.xml``.

    In a wheel the ``models`` folder is installed as the package data ``twin.models``;
    in a plain source checkout it is the ``models`` folder beside ``twin``.
    """
    try:
        candidate = Path(str(resources.files("twin.models").joinpath("heli2dof.xml")))
        if candidate.is_file():
            return candidate
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parent.parent / "models" / "heli2dof.xml"
