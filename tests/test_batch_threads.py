"""The batched ANNIBOCC's compiled step on several threads: every rig the same floats, the
same errors and the same committed state as on one thread; the sweep's rows unchanged."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from controllers import _annibocc_kernel, annibocc_batch, make_reference
from controllers.annibocc_batch import BatchANNIBOCC, run_chunks
from controllers.errors import ConstraintBreach, NonFiniteOutput
from twin.plant.params import load_params

needs_numba = pytest.mark.skipif(not _annibocc_kernel.AVAILABLE, reason="needs numba")


def _pair(monkeypatch, n: int, nthread: int) -> tuple[BatchANNIBOCC, BatchANNIBOCC]:
    """The same law on one thread and on ``nthread``, chunks of 3 rigs."""
    monkeypatch.setattr(annibocc_batch, "MIN_CHUNK_RIGS", 3)
    p = load_params("paper")
    one = BatchANNIBOCC(p.model(), p.control_period, n, rng=np.random.default_rng(5))
    many = BatchANNIBOCC(p.model(), p.control_period, n, rng=np.random.default_rng(5),
                         nthread=nthread)
    return one, many


def _outcome(law: BatchANNIBOCC, t: float, x: np.ndarray, ref) -> tuple:
    try:
        out = law.compute(t, x, ref)
    except (ConstraintBreach, NonFiniteOutput) as exc:
        return type(exc).__name__, str(exc), getattr(exc, "rig", None)
    return out.u_d, dict(out.diagnostics)


@needs_numba
@pytest.mark.parametrize("nthread", [2, 3])
def test_threaded_steps_are_the_one_thread_steps_bit_for_bit(monkeypatch, nthread) -> None:
    """Outputs, diagnostics, weights and previous inputs, and on an error (a NaN state, a
    breach on several rigs of several chunks) the same error naming the same rig and nothing
    committed."""
    n = 20
    one, many = _pair(monkeypatch, n, nthread)
    assert len(many._bounds) - 1 > nthread          # more chunks than threads: they claim
    ref = make_reference("paper")
    rng = np.random.default_rng(3)
    x = rng.normal(0.0, 0.01, (n, 4))
    errors = 0
    for k in range(60):
        t = k * one.dt
        y = x.copy()
        if k == 20:
            y[13, 2] = np.nan                 # a later chunk's state; an earlier one breaches
            y[2, 0] = 0.5
        if k == 30:
            y[[17, 8], 1] = 0.5               # two chunks breach: the lower rig is named
        if k == 40:
            y[[4, 16], 0] = [np.inf, 0.5]
        a, b = _outcome(one, t, y, ref(t)), _outcome(many, t, y, ref(t))
        if isinstance(a[0], str):
            errors += 1
            assert a == b
        else:
            assert np.array_equal(a[0], b[0])
            assert a[1].keys() == b[1].keys()
            for key in a[1]:
                assert np.array_equal(a[1][key], b[1][key]), key
        assert np.array_equal(one.weights, many.weights)
        assert np.array_equal(one.u_prev, many.u_prev)
        x += rng.normal(0.0, 0.0005, (n, 4))
    assert errors == 3
    many.close()


def test_run_chunks_returns_in_order_and_raises_the_lowest_chunks_error() -> None:
    with ThreadPoolExecutor(2) as pool:
        assert run_chunks(pool, 2, lambda i: i * i, 9) == [i * i for i in range(9)]

        def work(i: int) -> int:
            if i in (3, 6):
                raise ValueError(f"chunk {i}")
            return i

        with pytest.raises(ValueError, match="chunk 3"):
            run_chunks(pool, 2, work, 8)
    assert run_chunks(None, 0, lambda i: -i, 3) == [0, -1, -2]


def test_run_chunks_never_waits_for_a_helper_that_has_not_started() -> None:
    """A helper thread that is busy (a loaded machine) leaves every chunk to the calling
    thread; when it starts at last it finds nothing left and touches nothing."""
    release = threading.Event()
    who: list[str] = []
    with ThreadPoolExecutor(1) as pool:
        pool.submit(release.wait)                       # the only helper is busy
        results = run_chunks(pool, 1, lambda i: who.append(threading.current_thread().name)
                             or i, 5)
        assert results == list(range(5))
        assert who == [threading.current_thread().name] * 5
        release.set()
    assert len(who) == 5


def test_chunk_bounds_cover_every_rig_once() -> None:
    bounds = annibocc_batch._chunk_bounds
    assert bounds(1024, 2) == tuple(range(0, 1025, 128))
    assert bounds(1024, 1) == (0, 1024)
    assert bounds(100, 2) == (0, 100)          # fewer than two chunks of MIN_CHUNK_RIGS
    b = bounds(1000, 3)
    assert b[0] == 0 and b[-1] == 1000 and len(b) == 13
    assert min(np.diff(b)) >= annibocc_batch.MIN_CHUNK_RIGS
    with pytest.raises(ValueError, match="nthread"):
        p = load_params("paper")
        BatchANNIBOCC(p.model(), p.control_period, 4, nthread=0)


@needs_numba
def test_a_sweep_on_two_threads_gives_the_rows_of_one(monkeypatch) -> None:
    """Breaching rigs stop alone (the threaded law raises, the batch goes on without them):
    the same rows as on one thread."""
    from twin.sweep.engine import run_batch
    from twin.sweep.sampling import SweepSpec

    monkeypatch.setattr(annibocc_batch, "MIN_CHUNK_RIGS", 2)
    spec = SweepSpec(controller="annibocc", params="paper", perturb=0.1, initial_spread=0.2,
                     n=9, duration=0.3, seed=2)
    made: list[BatchANNIBOCC] = []
    real = BatchANNIBOCC.__init__

    def record(self, *a, **k) -> None:
        real(self, *a, **k)
        made.append(self)

    monkeypatch.setattr(BatchANNIBOCC, "__init__", record)
    rows = {nt: run_batch(spec, range(9), nthread=nt) for nt in (1, 2)}
    assert [c.nthread for c in made] == [1, 2]
    for r in (*rows[1], *rows[2]):
        r.pop("wall_s")
    assert rows[1] == rows[2]
    stops = [r["stop_reason"] for r in rows[2]]
    assert any(s.startswith("constraint breach") for s in stops) and "completed" in stops
