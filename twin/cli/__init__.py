"""The ``heli2dof`` command line: :func:`main` and one module per command."""

from twin.cli.main import main

__all__ = ["main"]
