"""``validate --nominal FILE``: a bad nominal file is named as --nominal's, not --params'
(before, ``--nominal neg.toml`` said "--params: neg.toml: field 'm' must be > 0")."""

from __future__ import annotations

import pytest
from _support import cli_error

from twin.cli.presets import preset_toml
from twin.plant.params import PRESETS


@pytest.fixture
def bad(tmp_path):
    text = preset_toml(PRESETS["quanser-heli"]).replace("\nm = 1.3872\n", "\nm = -1\n")
    path = tmp_path / "neg.toml"
    path.write_text(text)
    return path


def test_a_bad_nominal_file_names_nominal(bad, capsys):
    line = cli_error(["validate", "run.rrd", "--params", "quanser-heli", "--nominal",
                      str(bad), "--controller", "pid"], capsys)
    assert f"error: --nominal: {bad}: field 'm' must be > 0" in line, line


def test_a_bad_params_file_still_names_params(bad, capsys):
    line = cli_error(["validate", "run.rrd", "--params", str(bad), "--nominal",
                      "quanser-heli", "--controller", "pid"], capsys)
    assert f"error: --params: {bad}: field 'm' must be > 0" in line, line


def test_an_unknown_nominal_preset_names_nominal(capsys):
    line = cli_error(["validate", "run.rrd", "--params", "quanser-heli", "--nominal",
                      "quanser-hely", "--controller", "pid"], capsys)
    assert "error: --nominal: unknown parameter set 'quanser-hely'" in line, line
