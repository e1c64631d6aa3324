"""The sweep's lean batched law (``BatchANNIBOCC(diagnostics=False)``): the controls, the
weights, the errors and the sweep's rows of the full law, byte for byte."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers import _annibocc_kernel, annibocc_batch, make_reference
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.errors import ConstraintBreach, NonFiniteOutput
from twin.plant.params import load_params


def _outcome(law: BatchANNIBOCC, t: float, x: np.ndarray, ref) -> tuple:
    try:
        out = law.compute(t, x, ref)
    except (ConstraintBreach, NonFiniteOutput) as exc:
        return type(exc).__name__, str(exc), getattr(exc, "rig", None)
    return out.u_d.tobytes(), out.diagnostics


@pytest.mark.parametrize("backend,nthread", [("numba", 1), ("numba", 2), ("numpy", 1)])
def test_the_lean_law_gives_the_full_laws_controls_weights_and_errors(
        monkeypatch, backend: str, nthread: int) -> None:
    """Over steps with breaches and non-finite states in several chunks: the same u_d bytes,
    the same error naming the same rig, the same weights and previous inputs after each;
    the lean law returns no diagnostics, the full one all of them."""
    if backend == "numba" and not _annibocc_kernel.AVAILABLE:
        pytest.skip("needs numba")
    monkeypatch.setattr(annibocc_batch, "MIN_CHUNK_RIGS", 3)
    p = load_params("paper")
    full, lean = (BatchANNIBOCC(p.model(), p.control_period, 20, rng=np.random.default_rng(5),
                                backend=backend, nthread=nthread, diagnostics=d)
                  for d in (True, False))
    ref = make_reference("paper")
    rng = np.random.default_rng(3)
    x = rng.normal(0.0, 0.01, (20, 4))
    errors = 0
    for k in range(60):
        t = k * full.dt
        y = x.copy()
        if k == 20:
            y[13, 2], y[2, 0] = np.nan, 0.5
        if k == 30:
            y[[17, 8], 1] = 0.5
        a, b = _outcome(full, t, y, ref(t)), _outcome(lean, t, y, ref(t))
        if isinstance(a[0], str):
            errors += 1
            assert a == b
        else:
            assert a[0] == b[0]
            assert len(a[1]) == 10 and b[1] == {}
        assert full.weights.tobytes() == lean.weights.tobytes()
        assert full.u_prev.tobytes() == lean.u_prev.tobytes()
        x += rng.normal(0.0, 0.0005, (20, 4))
    assert errors == 2
    full.close()
    lean.close()


def _sweep(monkeypatch, lean: bool) -> tuple[list[bytes], str, list[BatchANNIBOCC]]:
    """Every control step's ``u_d`` and the rows of a small sweep (breaches, noise), with the
    sweep's law lean (as it runs) or forced full."""
    from twin.sweep.engine import run_batch
    from twin.sweep.sampling import SweepSpec

    monkeypatch.setattr(BatchANNIBOCC, "lean", lean)
    made: list[BatchANNIBOCC] = []
    controls: list[bytes] = []
    real_init, real_compute = BatchANNIBOCC.__init__, BatchANNIBOCC.compute

    def init(self, *a, **k) -> None:
        real_init(self, *a, **k)
        made.append(self)

    def compute(self, t, x, ref):
        out = real_compute(self, t, x, ref)
        controls.append(out.u_d.tobytes())
        return out

    monkeypatch.setattr(BatchANNIBOCC, "__init__", init)
    monkeypatch.setattr(BatchANNIBOCC, "compute", compute)
    spec = SweepSpec(controller="annibocc", params="paper", perturb=0.3, initial_spread=0.2,
                     noise=0.002, n=12, duration=0.4, seed=4)
    rows = run_batch(spec, range(12), nthread=2)
    for r in rows:
        r.pop("wall_s")
    monkeypatch.undo()
    return controls, json.dumps(rows, sort_keys=True), made


def test_the_sweeps_lean_law_gives_the_full_laws_controls_and_rows(monkeypatch) -> None:
    """``heli2dof sweep`` builds its law without diagnostics; every control step and every
    row is the same, byte for byte, as with the full law."""
    c_lean, rows_lean, made_lean = _sweep(monkeypatch, True)
    c_full, rows_full, made_full = _sweep(monkeypatch, False)
    assert [m.diagnostics for m in made_lean] == [False]
    assert [m.diagnostics for m in made_full] == [True]
    assert c_lean == c_full and len(c_lean) > 100
    assert rows_lean == rows_full
    stops = [r["stop_reason"] for r in json.loads(rows_lean)]
    assert any(s.startswith("constraint breach") for s in stops) and "completed" in stops


def test_a_law_pickled_before_the_flag_steps_with_diagnostics() -> None:
    p = load_params("paper")
    law = BatchANNIBOCC(p.model(), p.control_period, 3)
    state = law.__getstate__()
    del state["diagnostics"], state["_diag_size"]
    old = BatchANNIBOCC.__new__(BatchANNIBOCC)
    old.__setstate__(state)
    out = old.compute(0.0, np.zeros((3, 4)), make_reference("paper")(0.0))
    assert old.diagnostics and len(out.diagnostics) == 10
