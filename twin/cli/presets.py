"""heli2dof presets: list the plant parameter presets, or print one as a TOML template.

Examples:

    heli2dof presets                                  # names, rates, limits, sources
    heli2dof presets --show quanser-heli > rig.toml   # edit, then:
    heli2dof simulate --params rig.toml
"""

from __future__ import annotations

import argparse

import numpy as np

from twin.cli.parsing import plain
from twin.plant.params import PRESET_NAMES, PRESETS, HeliParams

__all__ = ["add_parser", "run_presets", "preset_toml"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``presets`` command."""
    p = sub.add_parser("presets", help="list the parameter presets, or print one as TOML",
                       description=plain(__doc__))
    p.add_argument("--show", choices=PRESET_NAMES, default=None, metavar="NAME",
                   help=f"print preset NAME ({', '.join(PRESET_NAMES)}) as a TOML file that "
                        "--params accepts (default: list them all)")
    p.set_defaults(func=run_presets)
    return p


def preset_toml(params: HeliParams) -> str:
    """``params`` as a TOML document that :func:`~twin.plant.params.load_params` reads back
    to an equal parameter set, headed by comments saying so."""
    import tomli_w

    head = (f"# heli2dof parameter set '{params.name}' (SI units: kg, m, s, rad, V).\n"
            f"# Source: {params.source or 'not stated'}\n"
            "# Edit the values, then: heli2dof simulate --params THIS_FILE.toml\n")
    return head + tomli_w.dumps(params.to_dict())


def _limits(params: HeliParams) -> str:
    v = np.asarray(params.voltage_limits, dtype=float)
    return ("none" if not np.all(np.isfinite(v))
            else " / ".join(f"±{x:g} V" for x in v))


def run_presets(args: argparse.Namespace) -> int:
    """Execute ``heli2dof presets``; returns the exit status."""
    if args.show is not None:
        print(preset_toml(PRESETS[args.show]), end="")
        return 0
    for name, params in PRESETS.items():
        print(f"{name}\n  rate {1.0 / params.control_period:g} Hz, voltage limits (pitch / yaw) "
              f"{_limits(params)}\n  source: {params.source or 'not stated'}")
    print("\nprint one as TOML: heli2dof presets --show NAME")
    return 0
