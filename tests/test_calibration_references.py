"""References a lab measures (``--reference NAME=VALUE:UNCERTAINTY``), excitation judged by
what a parameter does to the fit, zero-voltage logs, and the synthetic identification case
of issue 19 item 4 through the CLI.

The synthetic case: the ``quanser-heli`` rig with its six plant constants (Dp, Dy, Kpp, Kpy,
Kyp, Kyy) moved by 10-25 %, 30 s of PRBS on both axes, both axes free. With the references
exact but unstated, the budgets hold them at 25 % and nothing comes out identified; with
the references given as measured, at least 4 of the 6 must come out identified and within
5 %, and nothing reported identified may be more than 5 % off.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from twin.calibration.fit import EXCITATION_MIN_FIT, _excitation
from twin.calibration.logs import read_log
from twin.calibration.numbers import finite_number
from twin.calibration.references import DEFAULT_UNCERTAINTY, parse_reference, parse_references
from twin.cli.main import main as heli2dof
from twin.plant.params import PRESETS, load_params

SIX = {"Dp": 1.15, "Dy": 0.85, "Kpp": 1.2, "Kpy": 0.8, "Kyp": 1.25, "Kyy": 0.9}


@pytest.mark.parametrize("text, name, value, unc", [
    ("m=1.075:0.5%", "m", 1.075, 0.005375),
    ("L=0.186:1mm", "L", 0.186, 0.001),
    ("L=0.186:0.1cm", "L", 0.186, 0.001),
    ("m=1.0:2g", "m", 1.0, 0.002),
    ("Jp=0.0219:1e-4", "Jp", 0.0219, 1e-4),
    ("B1=0.2:20mV", "B1", 0.2, 0.02),
])
def test_reference_values_and_uncertainties(text, name, value, unc) -> None:
    r = parse_reference(text)
    assert (r.name, r.value) == (name, value)
    assert r.uncertainty == pytest.approx(unc)


def test_reference_defaults_by_kind() -> None:
    assert DEFAULT_UNCERTAINTY["mass"] == (0.5, "%")
    assert parse_reference("m=2.0").uncertainty == pytest.approx(0.01)
    assert parse_reference("L=0.186").uncertainty == pytest.approx(1e-3)
    assert parse_reference("Jy=0.04").uncertainty == pytest.approx(0.002)
    assert "default" in parse_reference("Jy=0.04").stated


@pytest.mark.parametrize("text, match", [
    ("x=1", "not a parameter"),
    ("m=1:1mm", "does not apply to a mass"),
    ("L=abc", "not a number"),
    ("L=inf:1mm", "value 'inf' is not finite"),
    ("m=nan", "value 'nan' is not finite"),
    ("L=0.1:-1mm", "not a number|>= 0"),
    ("m", "NAME=VALUE"),
])
def test_bad_references_are_refused(text, match) -> None:
    with pytest.raises(ValueError, match=match):
        parse_reference(text)


def test_a_reference_given_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="twice"):
        parse_references(["m=1", "m=1.1"])


def test_excitation_is_absolute_not_relative_to_the_largest_column() -> None:
    """A column a million times smaller than a huge one still counts when moving its
    parameter by 10 % moves the fit by more than the threshold (the Kyy/Kpy bug)."""
    seg = [slice(0, 100)]
    jac = np.zeros((100, 3))
    jac[:, 0] = 1e4                 # a huge sensitivity
    jac[:, 1] = 1e-3                # small, but moving it by 10 % changes the fit by 0.1 %
    steps = np.array([0.1, 0.1, 0.1]) * 1.0
    effect = _excitation(jac, seg, steps)
    assert effect[1] >= EXCITATION_MIN_FIT > effect[2] == 0.0
    assert np.linalg.norm(jac[:, 1]) < 1e-6 * np.linalg.norm(jac[:, 0])   # the old test's "dead"


def test_a_zero_voltage_log_is_accepted(tmp_path) -> None:
    """A free spin-down (rotors still) is a legitimate log, plain or gzip-compressed, and
    --start's cut estimates the initial rate from the angles."""
    t = np.arange(0, 6, 0.002)
    psi = np.where(t < 1, 0.0, 2.0 * (t - 1) - 0.1 * (t - 1) ** 2)
    rows = (f"{a:.3f},0,{b:.9f}" for a, b in zip(t, psi, strict=True))
    text = "time,yaw_voltage,yaw_angle\n" + "\n".join(rows)
    path = tmp_path / "spin.csv.gz"
    with gzip.open(path, "wt") as fh:
        fh.write(text)
    lg = read_log(path, PRESETS["paper"], columns={"time": "time", "Vy": "yaw_voltage",
                                                   "psi": "yaw_angle"}, lock="pitch")
    assert not np.any(lg.u) and lg.measured_axes == (1,)
    cut = lg.after(2.0)
    assert cut.t[0] == 0.0 and cut.rate0[1] == pytest.approx(2.0 - 0.2 * 1.0, rel=1e-3)


def _hidden(tmp_path: Path) -> Path:
    base = PRESETS["quanser-heli"]
    hidden = base.replace(name="heli-six", **{k: getattr(base, k) * f for k, f in SIX.items()})
    path = tmp_path / "heli-six.toml"
    hidden.save(path)
    return path


@pytest.mark.slow
def test_synthetic_heli_identifies_four_of_six_with_references_through_the_cli(tmp_path) -> None:
    """Issue 19, item 4: references given as measured -> >= 4 of the 6 moved constants
    identified within 5 %, and nothing reported identified more than 5 % off."""
    hidden = _hidden(tmp_path)
    rrd = tmp_path / "both.rrd"
    assert heli2dof(["simulate", "--controller", "excitation", "--excitation", "prbs",
                     "--amplitude", "7", "8", "--offset", "9", "0", "--seed", "1",
                     "--params", str(hidden), "--duration", "30", "--rrd", str(rrd),
                     "--quiet"]) == 0
    base = PRESETS["quanser-heli"]
    summary = tmp_path / "summary.json"
    # as measured: a scale, a ruler, pendulum tests of both inertias, the gear's datasheet,
    # a voltage ramp for the deadband, a balance test (no pendulum offset) and decay tests
    # (no bearing friction); each value the hidden rig's own
    refs = [f"m={base.m}:0.5%", f"L={base.L}:1mm", f"Jp={base.Jp}:0.5%", f"Jy={base.Jy}:0.5%",
            f"kappa={base.kappa}:0.5%", f"B1={base.B1}:0.005", f"B2={base.B2}:0.005",
            "h=0:0.2mm", "coulomb_pitch=0:0.0005", "coulomb_yaw=0:0.0005"]
    argv = ["calibrate", str(rrd), "--params", "quanser-heli", "--out",
            str(tmp_path / "fit.toml"), "--summary", str(summary), "--starts", "2", "--quiet"]
    for r in refs:
        argv += ["--reference", r]
    assert heli2dof(argv) == 0
    s = json.loads(summary.read_text())
    rig = load_params(hidden)
    errors = {n: (p["value"] - getattr(rig, n)) / getattr(rig, n) if getattr(rig, n) else np.inf
              for n, p in s["parameters"].items()}
    identified = {n for n, p in s["parameters"].items() if p["identified"]}
    off = {n: f"{100 * errors[n]:+.1f} %" for n in identified if abs(errors[n]) > 0.05}
    assert not off, f"reported identified but off: {off}"
    assert len(identified & set(SIX)) >= 4, (identified, errors, s["parameters"])


@pytest.mark.parametrize("text, value, reason", [
    ("1.5", 1.5, None), (" -2e-3 ", -2e-3, None), ("abc", None, "is not a number"),
    ("", None, "is not a number"), ("inf", None, "is not finite"),
    ("-Infinity", None, "is not finite"), ("nan", None, "is not finite"),
])
def test_one_number_and_finite_check_for_columns_and_references(text, value, reason) -> None:
    """``--columns NAME@OFFSET`` and ``--reference NAME=VALUE`` share
    :func:`finite_number`; each wraps its reason in its own error (LogError, ValueError)."""
    if reason is None:
        assert finite_number(text) == value
        return
    with pytest.raises(ValueError, match=f"^{reason}$"):
        finite_number(text)
