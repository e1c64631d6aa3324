"""The judged kind, synthetic (tools/heldout_judged.py; docs/calibration.md section 9, "The
judged kind, synthetic: the README's recipe from the preset"): logs of issue 19's judged kind
written from plausible unit F files, read by the README's own column map."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.cli.main import main as heli2dof
from twin.plant.params import load_params

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import heldout_judged as hj  # noqa: E402  (tools/heldout_judged.py)

sys.path.remove(str(ROOT / "tools"))


def _readme_c2() -> str:
    """The README's 2-DOF column map, as a judge copies it."""
    m = re.search(r"^C2=(\S+)", (ROOT / "README.md").read_text(), re.M)
    assert m, "README.md lost its C2= line"
    return m.group(1)


def test_the_protocols_drive_the_rotors_they_name():
    t = np.arange(0.0, 35.0, 0.002)
    issue = hj.PROTOCOLS["issue"].voltages(t)
    assert np.all(issue[(t >= 1) & (t < 18), 0] == 10) and np.all(issue[t >= 18, 0] == 0)
    assert np.all(issue[t >= 18, 1] == 10) and np.all(issue[t < 18, 1] == 0)
    assert np.all(issue[t < 1] == 0)
    tail = hj.PROTOCOLS["tail-first"].voltages(t)
    assert np.array_equal(tail[:, ::-1], issue)
    gaps = hj.PROTOCOLS["gaps"].voltages(t)
    assert np.all(gaps[(t >= 10) & (t < 16)] == 0) and np.all(gaps[t >= 26] == 0)
    assert hj.PROTOCOLS["v14"].voltages(t).max() == 14


def test_a_perturbed_file_moves_each_parameter_within_its_uncertainty(tmp_path):
    base = load_params(hj.HIDDEN["published"])
    a = load_params(hj.perturbed(hj.HIDDEN["published"], 1, tmp_path / "a.toml"))
    again = load_params(hj.perturbed(hj.HIDDEN["published"], 1, tmp_path / "b.toml"))
    other = load_params(hj.perturbed(hj.HIDDEN["published"], 2, tmp_path / "c.toml"))
    for name, (u, unit) in hj.PERTURBATION.items():
        v0, v = getattr(base, name), getattr(a, name)
        bound = abs(v0) * u / 100 if unit == "%" else u
        assert abs(v - v0) <= bound * (1 + 1e-12), name
        assert getattr(again, name) == v
    assert any(getattr(other, n) != getattr(a, n) for n in hj.PERTURBATION)
    assert a.beam_izz == pytest.approx(a.beam_iyy) and a.L == base.L == 0.0


def test_a_judged_log_is_on_the_encoder_grid_and_its_own_file_scores_it(tmp_path):
    """A short log of the judged kind (both rotors in turn, both axes free) from the published
    file: angles on 2048 / 4096 counts/rev, read by the README's C2 and re-simulated by its
    own file to > 98 % (measured 99.7 / 100.0 %)."""
    proto = hj.Protocol("short", 8.0, (hj.Pulse(0, 10.0, 1.0, 5.0), hj.Pulse(1, 10.0, 5.0, 8.0)),
                        "test")
    log = tmp_path / "j.csv"
    info = hj.write_judged_log(hj.HIDDEN["published"], proto, log)
    a = np.loadtxt(log, delimiter=",", skiprows=1)
    assert info["samples"] == len(a) == 4001
    for col, counts in ((3, 2048), (4, 4096)):
        k = a[:, col] / (2 * np.pi / counts)
        assert np.abs(k - np.round(k)).max() < 1e-3 and np.ptp(k) > 50
    assert 0 <= info["reversals"] < 0.2
    entry = _score_by_the_published_file(log, tmp_path / "s.json")
    assert entry["pitch"] > 98.0 and entry["yaw"] > 98.0


def _score_by_the_published_file(log, out) -> dict:
    """The README's judge command on ``log`` (``--score-only`` by the published file, the
    README's C2): the log's entry of the summary written to ``out``."""
    assert heli2dof(["calibrate", str(log), "--params", str(hj.HIDDEN["published"]),
                     "--columns", _readme_c2(), "--score-only", "--quiet",
                     "--summary", str(out)]) in (0, 1)
    return json.loads(out.read_text())["logs"][0]


def test_the_readmes_columns_read_a_yaw_that_turns_more_than_five_times(tmp_path):
    """14 V on the main rotor turns unit F's yaw past 31.4 rad (five turns) within 13 s; an
    undeclared yaw column is refused there as degrees, so the README's C2 declares ``:rad``
    (before: ``psi=yaw_angle``, the judge's 2-DOF command refused such a log)."""
    proto = hj.Protocol("v14-short", 16.0, (hj.Pulse(0, 14.0, 1.0, 16.0),), "test")
    log = tmp_path / "v14.csv"
    assert hj.write_judged_log(hj.HIDDEN["published"], proto, log)["yaw_reach_rad"] > 31.5
    entry = _score_by_the_published_file(log, tmp_path / "s.json")
    assert entry["pitch"] > 98.0 and entry["yaw"] > 98.0


def test_holding_a_hinge_inertia_leaves_a_physical_bases_torques_alone():
    """On the ideal structure Jy is the yaw inertia, so holding it at base rescales the yaw
    torques with it (``_rescaled``). On a physical base Jy is the hinge's remainder beside
    beam_izz (the gauge): the preset's Jy is 36x below unit F's, and that rescale cut Dy and
    coulomb_yaw 36x at the hold (the 14 V judged log then fitted to 77.8 % in pitch)."""
    from twin.calibration.fit import _rescaled

    aero = load_params("quanser-aero")
    unit = load_params(hj.HIDDEN["published"])
    assert _rescaled(unit, aero, {"Jy"}, ["Dy", "coulomb_yaw"]) == {}
    ideal = load_params("quanser-heli")
    moved = _rescaled(ideal.replace(Jy=2 * ideal.Jy, Dy=2 * ideal.Dy), ideal, {"Jy"}, ["Dy"])
    assert moved["Dy"] == pytest.approx(ideal.Dy)


def test_a_hold_of_jy_that_spoils_a_physical_fit_is_undone():
    """The spoil test of the tie rounds keeps a hold only of the base structure's gauges:
    on a physical base m, beam_iyy, beam_izz, not Jy (it was every REFERENCES member, so a
    Jy hold at the preset's value stayed whatever it cost: 'Jy held at base as the
    reference scale' in the judged logs' reports)."""
    from twin.calibration.fit import _gauge

    aero, ideal = load_params("quanser-aero"), load_params("quanser-heli")
    assert not _gauge("Jy", aero) and _gauge("beam_izz", aero) and _gauge("m", aero)
    assert _gauge("Jy", ideal) and _gauge("Jp", ideal)


def test_a_rotor_still_on_the_start_window_is_not_tied_there(tmp_path):
    """The start window (the first 10 s) of the issue's judged log sees only the main rotor;
    the tail rotor's constants, barely moved there by its drag on the turning beam, were
    tied and held at the preset's values before the tail ever ran (14 V judged log: 84.0 /
    92.1 % -> 90.3 / 97.4 % once they are left to the whole log)."""
    from twin.calibration.fit import _ROTOR, _still_rotors
    from twin.calibration.logs import parse_columns, read_log

    log = tmp_path / "j.csv"
    hj.write_judged_log(hj.HIDDEN["published"], hj.PROTOCOLS["tail-first"], log)
    whole = read_log(log, load_params("quanser-aero"), columns=parse_columns(_readme_c2()))
    window = whole.head(5001)
    assert _still_rotors([window]) == frozenset(_ROTOR["pitch"])
    assert _still_rotors([whole]) == frozenset()
