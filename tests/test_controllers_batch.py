"""Batched baselines (SMC, LQR+I, PID over arrays) against their single-rig laws, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import make_controller, make_reference
from controllers.errors import NonFiniteOutput
from controllers.lqr_batch import BatchLQR
from controllers.pid_batch import BatchPID
from controllers.smc_batch import BatchSMC
from twin.plant.params import PRESETS

CASES = [
    (BatchSMC, "smc", {}),
    (BatchSMC, "smc", {"backlash_inverse": True, "boundary_layer": 0.05}),
    (BatchLQR, "lqr", {}),
    (BatchLQR, "lqr", {"feedforward": "gravity"}),
    (BatchLQR, "lqr", {"feedforward": "equilibrium"}),
    (BatchPID, "pid", {}),
    (BatchPID, "pid", {"voltage_limits": (4.0, 3.0)}),
    (BatchPID, "pid", {"anti_windup": False, "decouple": False}),
]


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
@pytest.mark.parametrize(("cls", "name", "gains"), CASES)
def test_batched_law_equals_single_rig_law(cls, name, gains, preset) -> None:
    """Random states around the reference; every rig's u_d and state memory match exactly."""
    p = PRESETS[preset]
    model, dt, n = p.model(), p.control_period, 4
    batch = cls(model, dt, n, **gains)
    singles = [make_controller(name, model, dt, **gains) for _ in range(n)]
    ref = make_reference("paper")
    rng = np.random.default_rng(7)
    for k in range(200):
        r = ref(k * dt)
        x = np.concatenate([r.y_d + rng.normal(0, 0.2, (n, 2)), rng.normal(0, 0.5, (n, 2))], 1)
        out = batch.compute(k * dt, x, r)
        assert out.u_d.shape == (n, 2)
        for i, c in enumerate(singles):
            single = c.compute(k * dt, x[i], r)
            np.testing.assert_array_equal(out.u_d[i], single.u_d)
            for key, value in single.diagnostics.items():
                np.testing.assert_array_equal(out.diagnostics[key][i], value, err_msg=key)
    batch.reset()
    for c in singles:
        c.reset()
    r = ref(0.0)
    x = np.tile([0.05, -0.05, 0.1, 0.0], (n, 1))
    np.testing.assert_array_equal(batch.compute(0.0, x, r).u_d[0],
                                  singles[0].compute(0.0, x[0], r).u_d)


@pytest.mark.parametrize(("cls", "name", "gains"), CASES[::3])
def test_batched_law_rejects_bad_states(cls, name, gains) -> None:
    p = PRESETS["paper"]
    batch = cls(p.model(), p.control_period, 2, **gains)
    ref = make_reference("paper")(0.0)
    with pytest.raises(ValueError):
        batch.compute(0.0, np.zeros((3, 4)), ref)
    bad = np.zeros((2, 4))
    bad[1, 3] = np.inf
    with pytest.raises(NonFiniteOutput):
        batch.compute(0.0, bad, ref)
    with pytest.raises(TypeError):
        cls(p.model(), p.control_period, 2, no_such_gain=1.0)
    with pytest.raises(ValueError):
        cls(p.model(), p.control_period, 0)
    assert batch.describe()["n_rigs"] == 2


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_each_rig_follows_its_own_reference_row(backend) -> None:
    """A reference of (N, 2) rows (each rig its own) gives every rig what the single-rig law
    gives on its row; a shared (2,) reference after it still reaches every rig (the batched
    law copies either into its own rows)."""
    from controllers import BatchANNIBOCC
    from controllers.base import Reference

    p = PRESETS["paper"]
    model, dt, n = p.model(), p.control_period, 3
    batch = BatchANNIBOCC(model, dt, n, backend=backend)
    singles = [make_controller("annibocc", model, dt, backend=backend) for _ in range(n)]
    shift = np.array([[0.0, 0.0], [0.02, -0.03], [-0.01, 0.05]])
    ref = make_reference("paper")
    for k in range(20):
        r = ref(k * dt)
        rows = Reference(r.y_d + shift, np.tile(r.yd_dot, (n, 1)), np.tile(r.yd_ddot, (n, 1)))
        x = np.concatenate([rows.y_d + 0.002 * (k % 5), np.full((n, 2), 0.01)], axis=1)
        shared = k % 2 == 1
        out = batch.compute(k * dt, x, r if shared else rows)
        for i, c in enumerate(singles):
            own = r if shared else Reference(rows.y_d[i], rows.yd_dot[i], rows.yd_ddot[i])
            np.testing.assert_array_equal(out.u_d[i], c.compute(k * dt, x[i], own).u_d)
