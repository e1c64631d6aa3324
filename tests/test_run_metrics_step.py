"""RunMetrics: one step of every rig (the sweep's fast path) gives the general path's figures."""

from __future__ import annotations

import numpy as np

from twin.run.metrics import RunMetrics


def test_one_step_of_every_rig_equals_the_general_path_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    n = 64
    fast, general = (RunMetrics(n, np.array([0.1, 0.2])) for _ in range(2))
    for k in range(40):
        err, u, tau = (rng.normal(0, s, (n, 2)) for s in (0.08, 8.0, 8.0))
        if k % 7 == 0:   # a non-finite error and an unknown applied voltage
            err[3, 1] = np.nan
            tau[5, 0] = np.inf
        sent = np.clip(u, -10.0, 10.0)
        fast.add(err, u, tau, u_sent=sent)
        general.add(err[None], u[None], tau[None], u_sent=sent[None])
    for name, value in vars(general).items():
        np.testing.assert_array_equal(vars(fast)[name], value, err_msg=name)
    assert fast.summary(0, period=0.001, stopped_early=False, stop_reason="completed",
                        breached=False, wall_s=0.0) == general.summary(
        0, period=0.001, stopped_early=False, stop_reason="completed", breached=False,
        wall_s=0.0)
