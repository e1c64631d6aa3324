"""Parameter sets: presets, TOML round trip, and validation errors that name field and rule."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controllers.model import HeliModel
from controllers.parameters import Rule, field_table, param, specs
from twin.plant.params import PRESETS, HeliParams, ParameterError, load_params


def test_presets_hold_their_sources():
    p, q = PRESETS["paper"], PRESETS["quanser-heli"]
    assert (p.kappa, p.B1, p.B2) == (0.8, 0.2, -0.25)
    assert p.v_max_pitch is None and p.encoder_counts_pitch is None
    assert (q.v_max_pitch, q.v_max_yaw) == (24.0, 15.0)
    assert (q.encoder_counts_pitch, q.encoder_counts_yaw) == (4096, 8192)
    assert q.rest_pitch == pytest.approx(math.radians(-40.5))
    assert q.control_rate_hz == 1000.0 and q.timestep == pytest.approx(1e-3)
    np.testing.assert_allclose(q.encoder_resolution, [2 * math.pi / 4096, 2 * math.pi / 8192])


def test_toml_round_trip(tmp_path, preset):
    path = tmp_path / "rig.toml"
    preset.save(path)
    assert HeliParams.load(path) == preset
    assert load_params(str(path)) == preset


def test_derived_values_are_properties():
    p = PRESETS["paper"]
    q = p.replace(control_rate_hz=500.0, physics_substeps=2)
    assert q.control_period == pytest.approx(2e-3) and q.timestep == pytest.approx(1e-3)
    assert p.model().a1 == pytest.approx(p.Jp + p.m * p.L**2)


def _write(tmp_path, text: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


GOOD_PLANT = """[plant]
Jp = 0.0219
Jy = 0.022
Dp = 0.0071
Dy = 0.022
Kpp = 0.0011
Kpy = 0.0022
Kyp = -0.0027
Kyy = 0.0022
L = 0.0071
m = 1.075
"""


@pytest.mark.parametrize(
    ("patch", "field", "rule"),
    [
        (("m = 1.075", "m = 0.0"), "m", "> 0"),
        (("Jp = 0.0219", "Jp = -1.0"), "Jp", "> 0"),
        (("Jy = 0.022", "Jy = 0"), "Jy", "> 0"),
        (("L = 0.0071", "L = nan"), "L", "finite"),
        (("Dp = 0.0071", "Dp = inf"), "Dp", "finite"),
        (("Kpp = 0.0011", 'Kpp = "big"'), "Kpp", "number"),
        (("m = 1.075", "m = true"), "m", "number"),
        (("m = 1.075", "m = 1.075\nmass = 2.0"), "plant.mass", "unknown"),
    ],
)
def test_bad_plant_field_is_named(tmp_path, patch, field, rule):
    path = _write(tmp_path, GOOD_PLANT.replace(*patch))
    with pytest.raises(ParameterError) as err:
        HeliParams.load(path)
    assert field in str(err.value) and rule in str(err.value)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("section", "field", "rule"),
    [
        ("[backlash]\nkappa = 0.0", "kappa", "> 0"),
        ("[backlash]\nB1 = -0.1", "B1", "> 0"),
        ("[backlash]\nB2 = 0.3", "B2", "< 0"),
        ("[limits]\nv_max_pitch = -5.0", "v_max_pitch", "> 0"),
        ("[sensors]\nencoder_counts_yaw = 12.5", "encoder_counts_yaw", "integer"),
        ("[timing]\ncontrol_rate_hz = 0", "control_rate_hz", "> 0"),
        ("[wind]\nspeed = 3.0", "wind", "unknown"),
        ("[limits]\npitch_min = 0.5\npitch_max = 0.1", "pitch_max", "pitch_min"),
    ],
)
def test_bad_section_field_is_named(tmp_path, section, field, rule):
    path = _write(tmp_path, GOOD_PLANT + section + "\n")
    with pytest.raises(ParameterError) as err:
        HeliParams.load(path)
    assert field in str(err.value) and rule in str(err.value)


def test_missing_field_and_bad_toml(tmp_path):
    with pytest.raises(ParameterError, match="missing required field.*m"):
        HeliParams.load(_write(tmp_path, GOOD_PLANT.replace("m = 1.075\n", "")))
    with pytest.raises(ParameterError, match="not valid TOML"):
        HeliParams.load(_write(tmp_path, "[plant\nJp = "))
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"garbage [[[ \x00\xff")
    with pytest.raises(ParameterError, match="binary.toml: not valid TOML"):
        HeliParams.load(binary)
    with pytest.raises(ParameterError, match="cannot read"):
        HeliParams.load(tmp_path / "absent.toml")
    with pytest.raises(ParameterError, match="unknown parameter set"):
        load_params("no-such-preset")


def test_direct_construction_is_validated():
    with pytest.raises(ParameterError, match="'m' must be > 0"):
        PRESETS["paper"].replace(m=-1.0)
    with pytest.raises(ParameterError, match="singular"):
        PRESETS["paper"].replace(Kpp=1.0, Kpy=1.0, Kyp=1.0, Kyy=1.0)


def test_perturbed_is_seeded_and_bounded():
    p = PRESETS["paper"]
    a = p.perturbed(np.random.default_rng(3), 0.2)
    b = p.perturbed(np.random.default_rng(3), 0.2)
    assert a == b and a != p
    for name in ("Jp", "Kpp", "m", "L"):
        assert 0.8 * getattr(p, name) <= getattr(a, name) <= 1.2 * getattr(p, name)


def test_every_field_is_declared_once_with_metadata():
    plant = {s.name for s in specs(HeliModel)}
    rig = {s.name for s in specs(HeliParams)}
    assert {f.name for f in dataclasses.fields(HeliParams)} == rig   # no undeclared field
    assert plant < rig and PRESETS["paper"].model() == HeliModel(
        **{n: getattr(PRESETS["paper"], n) for n in plant})
    for s in specs(HeliParams):
        assert s.name in HeliParams.__doc__ and s.doc in HeliParams.__doc__
        assert s.section is not None or s.kind is str      # top-level fields are text


@dataclasses.dataclass(frozen=True, kw_only=True)
class _WithOffset(HeliParams):
    """A parameter set with one more plant field, declared only here."""

    z_offset: float = param(section="plant", unit="m", rule=Rule(">=", 0.0), ref="test",
                     uncertain=True, default=0.01, doc="centre-of-mass offset")


def test_a_new_field_is_validated_saved_loaded_and_perturbed(tmp_path):
    p = _WithOffset(**{f.name: getattr(PRESETS["paper"], f.name)
                       for f in dataclasses.fields(HeliParams)}, z_offset=0.02)
    path = tmp_path / "rig.toml"
    p.save(path)
    assert "z_offset = 0.02" in path.read_text().split("[backlash]")[0]   # in [plant]
    assert _WithOffset.load(path) == p
    with pytest.raises(ParameterError, match=r"field 'z_offset' must be >= 0 \(test\), got -1.0"):
        p.replace(z_offset=-1.0)
    q = p.perturbed(np.random.default_rng(1), 0.2)
    assert q.z_offset != p.z_offset and q.g == p.g
    assert 0.8 * p.z_offset <= q.z_offset <= 1.2 * p.z_offset
    assert "centre-of-mass offset" in field_table(_WithOffset)


def test_none_is_refused_where_a_field_is_not_optional():
    with pytest.raises(ParameterError, match="'Jp' must be given"):
        PRESETS["paper"].replace(Jp=None)
    assert PRESETS["paper"].replace(v_max_pitch=None).v_max_pitch is None
