"""Gains dataclasses (controllers.gains): one check for keywords, --gain, TOML and recordings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers import REGISTRY, GainError
from controllers.gains import load_gains_file, parse_assignment
from controllers.lqr import LQRGains
from controllers.pid import PIDGains
from controllers.smc import SMCGains


@pytest.mark.parametrize("text, want", [
    ("gamma=3", ("gamma", 3)), ("lam=0.25", ("lam", 0.25)), ("c1=[40, 7.07]", ("c1", [40, 7.07])),
    ("c1=40,7.07", ("c1", [40, 7.07])), ("adaptive_law=as_printed", ("adaptive_law", "as_printed")),
    ('rbf_input="raw"', ("rbf_input", "raw")), ("decouple=false", ("decouple", False)),
    (" k_a = 0.2 ", ("k_a", 0.2)),
])
def test_parse_assignment_reads_toml_values(text, want):
    assert parse_assignment(text) == want


@pytest.mark.parametrize("text", ["gamma", "=3", ""])
def test_parse_assignment_needs_key_and_equals(text):
    with pytest.raises(GainError, match="KEY=VALUE"):
        parse_assignment(text)


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_law_defaults_round_trip_through_json(name):
    gains_cls = REGISTRY[name].gains
    g = gains_cls()
    text = json.dumps(g.as_dict(), allow_nan=False)   # strict JSON: no inf, no NaN
    back = gains_cls.from_mapping(json.loads(text), source="json", law=name)
    assert back.as_dict() == g.as_dict()
    assert g.changed() == {}


@pytest.mark.parametrize("data, message", [
    ({"c3": 1.0}, "annibocc has no gain 'c3'"),
    ({"gamma": "fast"}, "gamma must be a number"),
    ({"gamma": True}, "gamma must be a number"),
    ({"gamma": -1.0}, "gamma must be > 0"),
    ({"nodes": 150.5}, "nodes must be an integer"),
    ({"c1": [1.0, 2.0, 3.0]}, "c1 must be a scalar, a pair"),
    ({"c1": [1.0, "x"]}, "c1 must be numbers"),
    ({"k_a": [0.1, float("nan")]}, "k_a must be finite"),
    ({"adaptive_law": "printed"}, "adaptive_law must be one of"),
    ({"rbf_scale": [1.0] * 7}, r"rbf_scale must have shape \(8,\)"),
    ({"sigma": -0.1}, "sigma must be >= 0"),
])
def test_annibocc_gains_reject_bad_values_naming_key_and_source(data, message):
    with pytest.raises(GainError, match=message) as info:
        REGISTRY["annibocc"].gains.from_mapping(data, source="tuned.toml", law="annibocc")
    assert str(info.value).startswith("tuned.toml: ")


def test_baseline_gains_check_types_and_shapes():
    with pytest.raises(GainError, match="backlash_inverse must be true or false"):
        SMCGains.from_mapping({"backlash_inverse": 1}, source="--gain")
    with pytest.raises(GainError, match=r"Q must have shape \(6,\) or \(6, 6\)"):
        LQRGains.from_mapping({"Q": [1.0, 2.0]}, source="--gain")
    with pytest.raises(GainError, match="feedforward must be one of"):
        LQRGains.from_mapping({"feedforward": "inverse"}, source="--gain")
    assert LQRGains(Q=[1, 2, 3, 4, 5, 6]).Q.shape == (6, 6)
    with pytest.raises(GainError, match="voltage_limits must be > 0"):
        PIDGains.from_mapping({"voltage_limits": [24.0, -1.0]}, source="--gain")


def test_pid_voltage_limits_survive_json_with_one_axis_unlimited():
    g = PIDGains(voltage_limits=(24.0, np.inf), kp=(1.0, 2.0))
    d = json.loads(json.dumps(g.as_dict(), allow_nan=False))
    assert d["voltage_limits"] == [24.0, None] and d["kd"] is None
    back = PIDGains.from_mapping(d, source="recording")
    np.testing.assert_array_equal(back.voltage_limits, [24.0, np.inf])
    assert back.changed() == {"kp": [1.0, 2.0], "voltage_limits": [24.0, None]}


def test_gains_are_immutable():
    g = SMCGains(surface_gain=(3.0, 4.0))
    with pytest.raises(ValueError):
        g.surface_gain[0] = 1.0
    with pytest.raises(AttributeError):
        g.boundary_layer = 1.0  # type: ignore[misc]


def test_load_gains_file_errors_name_the_file(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('c1 = [40.0, 7.071]\nlam = 0.3\nadaptive_law = "consistent"\n')
    assert load_gains_file(good) == {"c1": [40.0, 7.071], "lam": 0.3,
                                     "adaptive_law": "consistent"}
    bad = tmp_path / "bad.toml"
    bad.write_text("c1 = [40.0, \n")
    with pytest.raises(GainError, match="bad.toml: not valid TOML"):
        load_gains_file(bad)
    nested = tmp_path / "nested.toml"
    nested.write_text("[annibocc]\nc1 = 3\n")
    with pytest.raises(GainError, match="nested.toml: 'annibocc' is a table"):
        load_gains_file(nested)
    with pytest.raises(GainError, match="missing.toml: cannot read"):
        load_gains_file(tmp_path / "missing.toml")
