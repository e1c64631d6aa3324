"""Physics steps of 0.1 ms and less: the gear slack stays stable and keeps eq. (1).

Before the fix the gear's stiffness went as 1 / dt^2: at 0.1 ms (``physics_substeps = 10``
or ``control_rate_hz = 1e4``) a jump of u_d above about 30 V in one step tripped MuJoCo's
mjWARN_BADQACC, so every controller's first step failed ("the run did not start").
"""

from __future__ import annotations

import numpy as np
import pytest
from _support import gear_positions

from twin import Twin
from twin.cli.main import main
from twin.plant.backlash import play
from twin.plant.model_builder import GEAR_STEP_FLOOR, build_model
from twin.plant.params import PRESETS

SHORT_STEPS = [pytest.param({"physics_substeps": 10}, id="substeps-10"),
               pytest.param({"control_rate_hz": 1e4}, id="rate-1e4")]


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
@pytest.mark.parametrize("short", SHORT_STEPS)
def test_jumps_at_a_short_step_settle_onto_eq1(preset, short):
    p = PRESETS[preset].replace(**short)
    assert p.timestep < 2e-4
    tw = Twin(p)
    n = round(0.05 / tw.control_period)
    big = 300.0 if preset == "paper" else 20.0        # quanser-heli: within its +-24 / 15 V
    u = np.zeros((n, 2))
    u[n // 10:n // 2] = [big, -0.8 * big]
    u[n // 2:] = [-0.4 * big, 0.3 * big]
    got = gear_positions(tw, u)                              # main: SimulationUnstable at the jump
    ref = play(u, p.kappa, p.B1, p.B2)
    for k in (n // 2 - 1, n - 1):                    # settled before each jump ends
        np.testing.assert_allclose(got[k], ref[k], atol=1e-6 * big)


def test_smooth_input_at_a_short_step_matches_eq1():
    """A slow triangle (the fidelity test of tests/test_backlash.py, 4 s) at 0.1 ms."""
    p = PRESETS["paper"].replace(physics_substeps=10)
    tw = Twin(p)
    t = np.arange(0, 4.0, tw.control_period)
    tri = (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * t / 4.0))
    u = np.stack([10.0 * tri, -7.0 * tri], axis=1)
    ref = play(u, p.kappa, p.B1, p.B2)
    err = np.abs(gear_positions(tw, u) - ref).max(axis=0) / np.ptp(ref, axis=0)
    assert np.all(err <= 0.01), f"max |tau_mjcf - tau_ref| / span = {err}"


def test_the_default_step_keeps_its_own_constants():
    """At 1 ms and longer the gear follows the step (eq. (1)'s figures, bit for bit);
    below GEAR_STEP_FLOOR it keeps the constants of that step."""
    def servo_kp(**timing):
        m = build_model(PRESETS["paper"].replace(**timing))
        return float(m.actuator_gainprm[m.actuator("pitch_gear_servo").id, 0])

    default, slow = servo_kp(), servo_kp(control_rate_hz=500.0)
    assert default == pytest.approx(slow * 4.0)       # ~ 1 / dt^2 from 2 ms to 1 ms
    assert GEAR_STEP_FLOOR == PRESETS["paper"].timestep
    assert servo_kp(physics_substeps=10) == default
    assert servo_kp(control_rate_hz=1e5) == default


@pytest.mark.parametrize("field,value", [("physics_substeps", "10"),
                                         ("control_rate_hz", "1e4")])
def test_simulate_at_a_short_step_runs(tmp_path, capsys, field, value):
    """The command that failed: the paper twin with a 0.1 ms step, ANNIBOCC from rest."""
    from twin.cli.presets import preset_toml

    toml = preset_toml(PRESETS["paper"])
    key = f"{field} = "
    lines = [f"{key}{value}" if line.startswith(key) else line for line in toml.splitlines()]
    f = tmp_path / "short.toml"
    f.write_text("\n".join(lines) + "\n")
    code = main(["simulate", "--params", str(f), "--duration", "0.1", "--no-rrd", "--quiet"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "BADQACC" not in out.err
