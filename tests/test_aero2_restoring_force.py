"""tools/aero2_restoring_force.py: unit D's restoring-force surface (docs/calibration.md,
"The restoring-force surface of unit D"). A synthetic beam of known gravity, damping and
forcing, quantised like the AERO 2's encoder, checks that the method recovers the damping
law and shows no memory where there is none; the real logs' figures are recomputed where
``../shared/data/aero`` is present."""

from __future__ import annotations

import numpy as np
import pytest
from _support import load_tool

rfs = load_tool("aero2_restoring_force")

J, KT_ARM, REST = 0.0232, 1.9316e-6, -0.844


def _synthetic(c: float, fc: float, force_rms: float, seconds: float = 88.0,
               seed: int = 7) -> dict:
    """A pendulum beam like unit D's unweighted one: gravity 0.03 sin(theta - REST + 0.35)
    N m, a constant thrust that holds it 0.23 rad above its start pose REST, released from
    rest at REST (so it swings 0.23 rad about its rest, as the 8 V log does after its rise),
    viscous c and Coulomb fc, plus a band-limited random torque of ``force_rms``. Sampled
    at 500 Hz, the angle quantised to 2 pi/2880."""
    rng = np.random.default_rng(seed)
    h, sub = 0.002, 4
    n = int(seconds / h)
    t = np.arange(n) * h
    thrust = 0.03 * np.sin(0.58)
    w = np.full(n, np.sqrt(thrust / KT_ARM))
    noise = np.convolve(rng.standard_normal(n + 2000), np.ones(2000) / np.sqrt(2000), "same")
    forcing = force_rms * noise[1000:1000 + n] / noise.std()
    th, v, out = REST, 0.0, np.empty(n)
    for k in range(n):
        out[k] = th
        for _ in range(sub):
            a = (thrust + forcing[k] - 0.03 * np.sin(th - REST + 0.35) - c * v
                 - fc * np.tanh(v / 1e-3)) / J
            v += a * h / sub
            th += v * h / sub
    q = rfs.QUANTUM
    angle = np.round((out - REST) / q) * q
    acc = np.full(n, 9.81)
    return {"time": t, "pitch_angle": angle, "m0_speed_rad_s": w,
            "x_acc": acc * np.sin(REST), "z_acc": acc * np.cos(REST)}


def _reduce(cols):
    return rfs.reduce_log(cols, 0.35, KT_ARM, J)


def test_the_surface_recovers_a_known_beam_and_the_forcing_sets_its_resolution() -> None:
    """A memoryless beam (viscous 2.2e-3 N m s/rad, gravity slope 0.025 N m/rad at its rest,
    swinging 0.23 rad, like the 8 V log after its rise). Without forcing the swing fit finds
    c within 5 % and the slope at the rest within 3 %, and the memory test's late slope is
    within 10 % of the early one. With a band-limited random torque of 0.2 mN m (what keeps
    the late swing at a few hundredths of a radian, as on the 8 V log) three seeds spread c
    by 30 % and the late/early slope ratio by more than 0.15: the 8 V log's ratio (1.16) is
    within what forcing does to a beam without memory, so the test cannot show pre-sliding."""
    log = rfs.Log("syn", "-", (4.0, 27.0), (27.0, 88.0), 0.03)

    def measure(force_rms: float, seed: int) -> tuple[float, float, float, float]:
        s = _reduce(_synthetic(2.2e-3, 0.0, force_rms, seed=seed))
        assert abs(s.rest - REST) < 1e-9
        mem = rfs.memory_split(s, log)
        truth = 0.03 * np.cos(mem["centre"][0] - REST + 0.35)
        c = rfs.swing_fit(s, *log.swing)["viscous"]["coef"][0]
        return c, mem["early"][0], mem["late"][0], truth

    c, early, late, truth = measure(0.0, 1)
    assert c == pytest.approx(2.2e-3, rel=0.05)
    assert early == pytest.approx(truth, rel=0.03)
    assert late == pytest.approx(early, rel=0.10)
    runs = np.array([measure(2e-4, seed) for seed in (1, 2, 3)])
    assert np.ptp(runs[:, 0]) > 0.3 * 2.2e-3
    assert np.ptp(runs[:, 2] / runs[:, 1]) > 0.15


def test_the_window_laws_tell_coulomb_friction_from_quadratic_drag() -> None:
    """Pure Coulomb friction (0.3 mN m): the Coulomb constant each window's damping implies
    stays within 25 % of it while the swing's amplitude halves, and the quadratic-drag
    constant it would need grows with the falling amplitude (the 8 V log's pattern)."""
    s = _reduce(_synthetic(0.0, 3e-4, 0.0, seconds=40.0))
    rows = [r for r in rfs.window_laws(s, 4.0, 40.0) if r["A"] > 0.05]
    assert len(rows) >= 3
    assert rows[0]["A"] > 2.0 * rows[-1]["A"]
    for r in rows:
        assert r["Fc"] == pytest.approx(3e-4, rel=0.25)
    assert rows[-1]["cd"] > 3.0 * rows[0]["cd"]


DATA = rfs.DATA


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_unit_d_restoring_surface_figures() -> None:
    """docs/calibration.md, unit D's restoring-force surface (8 V log, window 0.35 s): the
    swing's damping is 2.2e-3 N m s/rad equivalent viscous, the dry-friction constant it
    implies stays 0.2-0.4 mN m while the amplitude falls from 0.22 to 0.08 rad, and the
    quadratic-drag constant the windows imply grows fivefold (air drag would hold it; the
    largest swing's is a quarter of the published files' 0.0305); the
    stiffness at the rest is 0.026 N m/rad in large swings and 0.030 in small ones; the beam
    leaves its start pose at 20 mN m of thrust where the swing's law holds 9."""
    log = rfs.LOGS[0]
    p = rfs.load_params(rfs.UNIT_D)
    s = rfs.reduce_log(rfs.read_log(DATA / log.file), 0.35,
                       p.thrust_pitch * p.rotor_arm_pitch, rfs.pitch_inertia(p))
    law = rfs.swing_fit(s, *log.swing)["viscous"]
    assert law["coef"][0] == pytest.approx(2.22e-3, abs=0.05e-3)
    rows = rfs.window_laws(s, 4.0, 28.0)
    assert [round(r["A"], 2) for r in rows] == [0.22, 0.16, 0.13, 0.08]
    assert all(2e-4 < r["Fc"] < 4.1e-4 for r in rows)
    assert rows[-1]["cd"] > 4.0 * rows[0]["cd"]
    assert rows[0]["cd"] < p.beam_drag_pitch / 3.5
    mem = rfs.memory_split(s, log)
    assert mem["early"][0] == pytest.approx(0.0258, abs=0.0005)
    assert mem["late"][0] == pytest.approx(0.0299, abs=0.0008)
    lo = rfs.lift_off(s, law)
    assert lo["thrust"] == pytest.approx(0.0202, abs=0.0005)
    assert lo["G_rest"] == pytest.approx(0.0091, abs=0.0005)


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_the_first_peak_braking_is_no_hinge_law_and_the_swing_law_replays_the_rest() -> None:
    """The 8 V beam brakes by 21 mN m while it first rises through -0.13..-0.06 rad from
    level (0.38 rad/s); rising through the same band later (0.13 rad/s) it shows none
    (|excess| < 0.5 mN m, where a viscous or quadratic law taking the first passage's would
    give 6.9 and 2.2 mN m). Replayed with the surface's own laws, no fit, from the log's
    state after that braking (3.0 s) the beam follows the first 27 s to 93.8 %; from the
    state before it (2.5 s), to less than 10 %; and from 27 s on they predict the late swing
    to less than 10 %, which a random forcing drives."""
    log = rfs.LOGS[0]
    p = rfs.load_params(rfs.UNIT_D)
    cols = rfs.read_log(DATA / log.file)
    s = rfs.reduce_log(cols, 0.35, p.thrust_pitch * p.rotor_arm_pitch, rfs.pitch_inertia(p))
    law = rfs.swing_fit(s, *log.swing)["viscous"]
    fp = rfs.first_passage(s, law)
    assert fp["first"][0] == pytest.approx(0.0210, abs=0.001)
    assert abs(fp["later"][0]) < 5e-4
    assert fp["later"][3][0] > 0.006 and fp["later"][3][1] > 0.002
    angle = cols["pitch_angle"] + s.rest
    early = s.t < 27.0
    after = rfs.replay(s, angle, law, 3.0)
    before = rfs.replay(s, angle, law, 2.5)
    assert rfs.fit_percent(angle[early], after[early]) == pytest.approx(93.8, abs=0.2)
    assert rfs.fit_percent(angle[early], before[early]) < 10.0
    # from 27 s the same laws predict the log's own late swing to less than 10 %: forced
    late = s.t >= 27.0
    assert rfs.fit_percent(angle[late], rfs.replay(s, angle, law, 27.0)[late]) < 10.0


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/aero is absent")
def test_both_beams_are_held_at_the_start_and_the_weight_is_no_rigid_point_mass() -> None:
    """The weighted beam leaves its start 1.53 s into a constant thrust with J theta'' =
    23 mN m while the thrust grew 0.07 mN m over the 0.3 s before: 23 mN m held it and let
    go, a hundred times the swing's dry friction; the unweighted one leaves at 0.58 s with
    14 mN m of which the thrust's growth gives 7. The weighted rise less the 8 V surface is
    no sinusoid of the weight (a cos + b sin leaves 3.7 of its 4.6 mN m RMS)."""
    p = rfs.load_params(rfs.UNIT_D)
    kt, inertia = p.thrust_pitch * p.rotor_arm_pitch, rfs.pitch_inertia(p)
    out = []
    for log, first, left, jacc, grew in ((rfs.LOGS[0], 0.490, 0.58, 0.0138, 0.0068),
                                         (rfs.LOGS[1], 1.554, 1.53, 0.0234, 0.0001)):
        cols = rfs.read_log(DATA / log.file)
        s = rfs.reduce_log(cols, 0.35, kt, inertia)
        angle = cols["pitch_angle"] + s.rest
        t1, t2 = rfs.release_time(s.t, angle)
        assert (t1, t2) == pytest.approx((first, left), abs=0.006)
        assert rfs.release_torque(s, angle, t2) == pytest.approx((jacc, grew), abs=0.0005)
        out.append((log, s))
    law8 = rfs.swing_fit(out[0][1], *rfs.LOGS[0].swing)["viscous"]
    wd = rfs.weight_difference(law8, out[1][1])
    assert wd["D"][0] == pytest.approx(0.0046, abs=0.0002)
    assert wd["a cos + b sin"][2] > 0.75 * wd["D"][0]
    assert wd["a cos + b sin + const"][1] / (0.01174 * 9.81) > 0.5  # a radius beyond the beam
