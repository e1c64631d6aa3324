"""StateSample: a slotted record (its attribute loads are on every control step's path)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.hal import open_rig
from twin.hal.base import StateSample


def test_state_sample_is_slotted_with_the_dataclass_behaviour() -> None:
    x, tau = np.zeros(4), np.ones(2)
    s = StateSample(3, 0.5, x, tau)
    # no instance __dict__: CPython 3.11 deoptimises attribute loads on a split one
    assert not hasattr(s, "__dict__")
    with pytest.raises(AttributeError):
        s.stamp = 1.0  # type: ignore[attr-defined]   # no attribute but the fields
    assert (s.seq, s.t, s.state, s.tau, s.true_state, s.rotor_speed) == (3, 0.5, x, tau,
                                                                         None, None)
    assert s.flags == {} and s.flags is not StateSample(3, 0.5, x, tau).flags
    flags = {"armed": True}
    k = StateSample(seq=1, t=0.0, state=x, tau=tau, true_state=x, flags=flags, rotor_speed=tau)
    assert k.flags is flags and k.true_state is x and k.rotor_speed is tau
    assert "StateSample(seq=1, t=0.0" in repr(k)


def test_sim_samples_through_the_safety_layer_are_fresh() -> None:
    rig = open_rig("sim:", params="paper")
    rig.open()
    rig.arm()
    a = rig.read()
    rig.write(np.array([1.0, 0.5]))
    b = rig.read()
    assert type(a) is StateSample and b.seq == a.seq + 1 and b.t > a.t
    for name in ("state", "tau", "true_state", "flags"):
        assert getattr(a, name) is not getattr(b, name)
    assert a.state is not a.true_state
    assert b.flags == {"armed": True, "saturated": False, "watchdog": False}
