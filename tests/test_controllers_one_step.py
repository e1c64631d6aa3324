"""One step per law: the single-rig and the batched step of every law agree bit for bit.

Issue 22 item 1. Each law's step is written once (:mod:`controllers.stepping` for the
baselines, :mod:`controllers.annibocc_law` for ANNIBOCC) and the single-rig, batched and
compiled paths run it, so every rig of a batch of any size gets exactly the floats of a
single-rig law fed the same states: ``u_d``, every diagnostic and the law's memory, step
after step, for a shared and for a per-rig reference. ANNIBOCC is held so on each backend
(numpy, and the compiled kernel where numba is installed).
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers import _annibocc_kernel, make_reference
from controllers.base import Reference
from controllers.registry import REGISTRY
from twin.plant.params import PRESETS

#: Gains that move every branch of each law off its default.
VARIANTS = {
    "annibocc": [{}, {"rbf_input": "normalised", "adaptive_law": "as_printed", "sigma": 0.0,
                      "k_a": 0.4, "nodes": 64}],
    "smc": [{}, {"backlash_inverse": True, "boundary_layer": 0.05}],
    "lqr": [{}, {"feedforward": "gravity"}, {"feedforward": "equilibrium"},
            {"feedforward": "none"}],
    "pid": [{}, {"voltage_limits": (4.0, 3.0)}, {"anti_windup": False, "decouple": False,
                                                 "gravity_feedforward": False}],
}
BACKENDS = ["numpy"] + (["numba"] if _annibocc_kernel.AVAILABLE else [])


def _cases() -> list:
    out = []
    for name, entry in REGISTRY.items():
        if entry.batch is None:
            continue
        assert name in VARIANTS, f"law {name} has a batched form but no case here"
        for gains in VARIANTS[name]:
            for backend in (BACKENDS if name == "annibocc" else [None]):
                extra = {} if backend is None else {"backend": backend}
                out.append(pytest.param(name, {**gains, **extra},
                                        id=f"{name}-{backend or 'floats'}-{gains}"))
    return out


def _memory(law) -> list[np.ndarray]:
    if hasattr(law, "state"):
        return [np.asarray(law.state, dtype=float)]
    return [np.asarray(law.weights), np.asarray(law.u_prev)]


@pytest.mark.parametrize("n_rigs", [1, 3, 8])
@pytest.mark.parametrize(("name", "gains"), _cases())
def test_every_rig_of_the_batch_is_the_single_rig_law(name, gains, n_rigs) -> None:
    p = PRESETS["paper"]
    entry, model, dt = REGISTRY[name], p.model(), p.control_period
    batch = entry.build_batch(model, dt, n_rigs, **gains)
    singles = [entry.build(model, dt, **gains) for _ in range(n_rigs)]
    ref = make_reference("paper")
    rng = np.random.default_rng(n_rigs)
    for k in range(60):
        r = ref(k * dt)
        if k % 2:   # a per-rig reference every other step
            r = Reference(r.y_d + rng.normal(0, 0.01, (n_rigs, 2)),
                          r.yd_dot + rng.normal(0, 0.1, (n_rigs, 2)),
                          r.yd_ddot + rng.normal(0, 0.1, (n_rigs, 2)))
        y = np.broadcast_to(r.y_d, (n_rigs, 2))
        x = np.concatenate([y + rng.normal(0, 0.02, (n_rigs, 2)),
                            rng.normal(0, 0.5, (n_rigs, 2))], 1)
        out = batch.compute(k * dt, x, r)
        for i, law in enumerate(singles):
            ri = Reference(*(np.array(np.broadcast_to(a, (n_rigs, 2))[i])
                             for a in (r.y_d, r.yd_dot, r.yd_ddot)))
            one = law.compute(k * dt, x[i].copy(), ri)
            np.testing.assert_array_equal(out.u_d[i], one.u_d, err_msg=f"u_d, step {k}")
            assert set(out.diagnostics) == set(one.diagnostics)
            for key, value in one.diagnostics.items():
                np.testing.assert_array_equal(out.diagnostics[key][i], value,
                                              err_msg=f"{key}, step {k}")
    for i, law in enumerate(singles):
        for mine, theirs in zip(_memory(law), _memory(batch), strict=True):
            np.testing.assert_array_equal(theirs[i], mine)
