"""A parameter file with a value the twin cannot integrate (``m = 1e308``: m g L overflows)
is refused at load with one error line naming the option, the file and the field.

Before: the run started and ended as "annibocc: non-finite u_d at t=0 s" (``m``, ``Kpp``,
``g``) or an internal error, OverflowError (``L = 1e308``), naming neither.
"""

from __future__ import annotations

import pytest
from _support import cli_error

from twin.cli.presets import preset_toml
from twin.plant.params import PRESETS, ParameterError, load_params
from twin.plant.plausibility import MAX_ACCEL, peak_accel, unrunnable

LOG = "finn_aero_cl_nominal_pd.csv.gz"   # any log: the refusal comes before it is read


def _file(tmp_path, preset="paper", **values):
    lines = [next((f"{k} = {v!r}" for k, v in values.items() if ln.startswith(f"{k} =")), ln)
             for ln in preset_toml(PRESETS[preset]).splitlines()]
    path = tmp_path / "rig.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("field", ["m", "L", "Kpp", "g"])
def test_simulate_names_the_option_the_file_and_the_field(tmp_path, capsys, field):
    path = _file(tmp_path, **{field: 1e308})
    line = cli_error(["simulate", "--params", str(path), "--duration", "0.05", "--no-rrd",
                      "--quiet"], capsys)
    assert f"error: --params: {path}: field '{field}' = 1e+308" in line
    assert "MuJoCo integrates" in line and "non-finite u_d" not in line


@pytest.mark.parametrize("command", [
    ["calibrate", "--out", "fit.toml", LOG],
    ["validate", "--controller", "pid", LOG],
    ["sweep", "--controller", "lqr", "--n", "2", "--duration", "0.1"],
    ["tune", "--controller", "lqr", "--trials", "1"],
    ["rig"],
    ["check-rig", "udpout:127.0.0.1:14599", "--yes"],
])
def test_every_command_names_the_option(tmp_path, capsys, command):
    path = _file(tmp_path, m=1e308)
    line = cli_error([*command, "--params", str(path)], capsys)
    said = f"--params {path}: " if command == ["rig"] else f"--params: {path}: "   # rig's form
    assert f"error: {said}field 'm' = 1e+308" in line, line


def test_a_physical_file_names_its_field(tmp_path):
    with pytest.raises(ParameterError, match=r"rig.toml: field 'thrust_pitch' = 1e\+300"):
        load_params(_file(tmp_path, "quanser-aero", thrust_pitch=1e300))


def test_two_fields_are_both_named():
    why = unrunnable(PRESETS["paper"].replace(m=1e308, L=1e308))
    assert "field 'L' = 1e+308 and field 'm' = 1e+308 make " in why


@pytest.mark.parametrize("name", list(PRESETS))
def test_the_presets_and_odd_but_runnable_sets_pass(name):
    assert peak_accel(PRESETS[name]) < 1e4 and unrunnable(PRESETS[name]) is None
    # a heavy point mass (m = 1e200 kg): odd, warned by implausible(), but integrable
    assert unrunnable(PRESETS["paper"].replace(m=1e200)) is None
    assert MAX_ACCEL == 1e10
