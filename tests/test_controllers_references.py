"""Reference generators: analytic derivatives, vectorisation and registry."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from controllers.base import FloatReference, Reference, reference_floats
from controllers.references import (
    REFERENCE_NAMES,
    PaperSinusoid,
    Ramp,
    Sinusoid,
    SquareWave,
    Step,
    make_reference,
)

SMOOTH = [
    PaperSinusoid(),
    Sinusoid(amplitude=(0.2, -0.1), frequency_hz=0.7, phase=(0.3, 1.0), offset=(0.05, 0.0)),
    Ramp(slope=(0.2, -0.3), t0=1.0, offset=0.1, limit=(0.5, 0.4)),
]


@pytest.mark.parametrize("ref", SMOOTH, ids=lambda r: r.name)
def test_derivatives_match_finite_differences(ref) -> None:
    t = np.linspace(0.013, 9.7, 97)
    h = 1e-6
    y, yd, ydd = ref.evaluate(t)
    yp, ydp, _ = ref.evaluate(t + h)
    ym, ydm, _ = ref.evaluate(t - h)
    smooth = np.all(np.abs((yp - 2 * y + ym) / h**2 - ydd) < 1e-2, axis=1)  # skip corners
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(((yp - ym) / (2 * h))[smooth], yd[smooth], atol=1e-7)
    np.testing.assert_allclose(((ydp - ydm) / (2 * h))[smooth], ydd[smooth], atol=1e-6)


def test_paper_reference_values() -> None:
    r = PaperSinusoid()(1.2)
    assert isinstance(r, Reference)
    np.testing.assert_allclose(r.y_d, [10 * math.pi * math.sin(1.2) / 180,
                                       20 * math.pi * math.sin(1.2) / 180], rtol=1e-15)
    np.testing.assert_allclose(r.yd_dot, np.radians([10, 20]) * math.cos(1.2), rtol=1e-14)
    np.testing.assert_allclose(r.yd_ddot, -r.y_d, rtol=1e-14)


def test_vectorised_equals_scalar() -> None:
    t = np.linspace(0, 5, 11)
    for ref in [*SMOOTH, Step((0.1, 0.2), t0=2.0), SquareWave((0.1, 0.05), period=2.0)]:
        y, yd, ydd = ref.evaluate(t)
        assert y.shape == yd.shape == ydd.shape == (11, 2)
        for k, tk in enumerate(t):
            r = ref(tk)
            np.testing.assert_array_equal(r.y_d, y[k])
            np.testing.assert_array_equal(r.yd_dot, yd[k])
            np.testing.assert_array_equal(r.yd_ddot, ydd[k])


def test_piecewise_signals() -> None:
    y, yd, ydd = Step((0.1, -0.2), t0=1.0, offset=0.05).evaluate([0.5, 1.0, 3.0])
    np.testing.assert_allclose(y, [[0.05, 0.05], [0.15, -0.15], [0.15, -0.15]])
    assert not yd.any() and not ydd.any()
    y, yd, _ = SquareWave((0.1, 0.2), period=4.0).evaluate([0.0, 1.9, 2.0, 3.9, 4.0])
    np.testing.assert_allclose(y[:, 0], [0.1, 0.1, -0.1, -0.1, 0.1])
    assert not yd.any()
    y, yd, _ = Ramp((1.0, -1.0), t0=1.0, limit=0.5).evaluate([0.0, 1.25, 3.0])
    np.testing.assert_allclose(y, [[0, 0], [0.25, -0.25], [0.5, -0.5]])
    np.testing.assert_allclose(yd, [[0, 0], [1, -1], [0, 0]])


def test_registry() -> None:
    assert REFERENCE_NAMES[0] == "paper"
    assert set(REFERENCE_NAMES) == {"paper", "sinusoid", "step", "square", "ramp"}
    assert isinstance(make_reference("step", amplitude=0.1), Step)
    with pytest.raises(ValueError):
        make_reference("triangle")
    with pytest.raises(TypeError):
        make_reference("sinusoid", amplitud=0.1)
    with pytest.raises(ValueError):
        Sinusoid(amplitude=(1, 2, 3))


def _old_sinusoid_sample(ref: Sinusoid, t: float) -> Reference:
    """``Sinusoid.__call__`` as it was before its per-step constants were precomputed."""
    w = 2.0 * math.pi * ref.frequency_hz
    (a0, a1), (p0, p1), (o0, o1) = ref.amplitude.tolist(), ref.phase.tolist(), ref.offset.tolist()
    t = float(t)
    s0, s1 = math.sin(w * t + p0), math.sin(w * t + p1)
    c0, c1 = math.cos(w * t + p0), math.cos(w * t + p1)
    return Reference(np.array((o0 + a0 * s0, o1 + a1 * s1)),
                     np.array((a0 * w * c0, a1 * w * c1)),
                     np.array((-a0 * w * w * s0, -a1 * w * w * s1)))


def _scenario_times() -> np.ndarray:
    """Every control step of the paper scenario (both ways a clock builds ``t``), plus edges."""
    from twin.plant.params import PRESETS
    from twin.run.scenario import PAPER_DURATION_S

    period = PRESETS["paper"].control_period
    n = int(round(PAPER_DURATION_S / period)) + 1
    summed = np.cumsum(np.full(n, period)) - period
    edges = [0.0, -0.0, -1e-300, 5e-324, -3.7, 1e6, 123456.789, math.pi, -math.pi / 2]
    return np.concatenate([np.arange(n) * period, summed, edges])


@pytest.mark.parametrize("ref", [
    PaperSinusoid(),
    SMOOTH[1],
    Sinusoid(amplitude=(0.3, -0.2), frequency_hz=0.37, phase=0.4, offset=(0.1, -0.05)),
    Sinusoid(amplitude=(0.3, 0.2), frequency_hz=0.5, phase=(0.0, -0.0)),   # -0.0 is no 0.0
    Sinusoid(amplitude=(0.0, 0.1), frequency_hz=0.0, phase=(-0.0, -0.0), offset=0.2),
], ids=["paper", "two_phases", "one_phase", "signed_zero_phases", "still"])
def test_sample_bit_equal_to_old_formula(ref) -> None:
    # The per-step sample (precomputed constants, shared trig, arrays filled in place) gives
    # the old formula's floats bit for bit over a whole paper scenario, in fresh (2,) arrays.
    prev = None
    for t in _scenario_times():
        got, want = ref(t), _old_sinusoid_sample(ref, t)
        assert isinstance(got, Reference)
        for name in ("y_d", "yd_dot", "yd_ddot"):
            g, w = getattr(got, name), getattr(want, name)
            assert type(g) is np.ndarray and g.dtype == np.float64 and g.shape == (2,)
            assert g.flags.writeable and g.flags.c_contiguous
            assert g.tobytes() == w.tobytes(), (name, float(t), g, w)
        if prev is not None:
            assert not np.shares_memory(got.y_d, prev.y_d)
        prev = got
    assert ref(np.float64(1.25)).y_d.tobytes() == ref(1.25).y_d.tobytes()
    assert ref(2).yd_dot.tobytes() == _old_sinusoid_sample(ref, 2).yd_dot.tobytes()


def test_a_float_sample_reads_as_a_reference_and_gives_its_floats_as_they_are() -> None:
    # The per-step sample holds six floats; its arrays are made once, where read, and a law
    # and the run log read the same floats whether a sample holds arrays or floats.
    got = PaperSinusoid()(0.7)
    assert isinstance(got, FloatReference) and isinstance(got, Reference)
    assert "_y_d" not in vars(got)                       # no array until one is read
    assert got.y_d is got.y_d and got.y_d.shape == (2,)  # made once, then kept
    arrays = Reference(got.y_d.copy(), got.yd_dot.copy(), got.yd_ddot.copy())
    assert reference_floats(got) == reference_floats(arrays) == got.floats
    assert all(type(v) is float for v in got.floats)
    with pytest.raises(FrozenInstanceError):
        got.y_d = np.zeros(2)  # type: ignore[misc]
