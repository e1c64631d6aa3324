"""``calibrate --reference`` for the physical structure's terms a lab can measure: the
beam's tilt and air drag, the rotors' reverse-thrust ratios, the soft pitch stop.

Before: ``--reference beam_tilt=0.155`` (and beam_drag_*, thrust_reverse_*, pitch_spring*)
was "not a parameter a lab states as a reference", although docs/calibration.md names an
instrument and an uncertainty for each. And ``--reference Dp=0`` took the friction's
default 10 % of 0: no uncertainty at all, without a word.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from twin.calibration.references import DEFAULT_UNCERTAINTY, KIND, parse_reference
from twin.plant.params import HeliParams

NEW = [("thrust_reverse_pitch=1.19", 0.05 * 1.19, "rotor bench"),
       ("thrust_reverse_yaw=1.5", 0.05 * 1.5, "rotor bench"),
       ("beam_drag_pitch=2e-4", 0.3 * 2e-4, "beam drag"),
       ("beam_drag_yaw=6.9e-5", 0.3 * 6.9e-5, "beam drag"),
       ("beam_tilt=0.155", 0.02, "tilt"),
       ("pitch_spring=0.02", 0.002, "spring"),
       ("pitch_spring_from=0.9", 0.01, "angle")]


@pytest.mark.parametrize("text, u, kind", NEW, ids=[n[0].split("=")[0] for n in NEW])
def test_the_new_references_take_their_kinds_default(text, u, kind):
    ref = parse_reference(text)
    assert ref.uncertainty == pytest.approx(u, rel=1e-12)
    assert f"(default, {kind})" in ref.stated


def test_angles_may_be_written_in_degrees_or_milliradians():
    assert parse_reference("beam_tilt=0.155:1deg").uncertainty == pytest.approx(math.pi / 180)
    assert parse_reference("pitch_spring_from=0.9:5mrad").uncertainty == pytest.approx(5e-3)
    with pytest.raises(ValueError, match="unit 'mm' does not apply to a tilt"):
        parse_reference("beam_tilt=0.1:1mm")


def test_every_reference_is_a_field_and_its_units_fit_the_field():
    fields = {f.name: f.metadata.get("unit") for f in dataclasses.fields(HeliParams)}
    for name, kind in KIND.items():
        assert name in fields, name
        assert kind in DEFAULT_UNCERTAINTY, kind
        if kind in ("tilt", "angle"):
            assert fields[name] == "rad", (name, fields[name])


@pytest.mark.parametrize("text", ["Dp=0", "beam_drag_pitch=0", "coulomb_yaw=0:5%"])
def test_a_relative_uncertainty_on_zero_is_refused(text):
    name = text.split("=")[0]
    with pytest.raises(ValueError, match=rf"--reference {name}=0: an uncertainty relative to "
                                         r"the value .* is none at 0"):
        parse_reference(text)
    assert parse_reference(f"{name}=0:0").uncertainty == 0.0          # exact, said so
    assert parse_reference(f"{name}=0:1e-5").uncertainty == 1e-5


def test_calibrate_takes_a_tilt_reference(tmp_path, capsys):
    from twin.cli.main import main

    lines = ["time,pitch_voltage,pitch_angle"]
    q = 2 * math.pi / 2048
    for k in range(1500):
        t = k / 500
        lines.append(f"{t!r},0,{q * round(0.3 * math.exp(-t) * math.cos(5 * t) / q)!r}")
    log = tmp_path / "swing.csv"
    log.write_text("\n".join(lines) + "\n")
    code = main(["calibrate", str(log), "--params", "quanser-aero", "--lock", "yaw",
                 "--columns", "time=time,Vp=pitch_voltage,theta=pitch_angle", "--score-only",
                 "--reference", "beam_tilt=0.155:1deg", "--reference",
                 "thrust_reverse_pitch=1.19"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "pitch" in out and "%" in out
