"""A plugin law whose instances take no attributes (``__slots__``, a frozen dataclass, a
slotted frozen dataclass) is guarded like any other: its own exception stops the run with
exit 1 and a line naming the law, the method and the error.

Before: the guard was left off such a law, so ``simulate --controller mylaws:Slotted``
whose compute raised was "internal error ... (a bug: please report it)", exit 70.
"""

from __future__ import annotations

import pickle
import sys
import textwrap

import pytest

from controllers.plugins import PluginLawError
from controllers.references import make_reference
from controllers.registry import make_controller
from twin.cli.main import main
from twin.plant.params import PRESETS

LAWS = textwrap.dedent('''
    from dataclasses import dataclass, field

    import numpy as np
    from controllers.base import ControlOutput, check_dt, state_floats


    class Slotted:
        __slots__ = ("model", "dt", "calls")
        name = "slotted"

        def __init__(self, model, dt, **gains):
            self.model, self.dt, self.calls = model, check_dt(dt), 0

        def reset(self):
            self.calls = 0

        def describe(self):
            return {"name": self.name, "dt": self.dt}

        def compute(self, t, x, ref):
            self.calls += 1
            if t >= 0.5:
                raise RuntimeError("boom in my slotted law")
            th, ps, thd, psd = state_floats(x, self.name, t)
            return ControlOutput(np.array([-50.0 * thd, -20.0 * psd]), {})


    @dataclass(frozen=True)
    class Frozen:
        model: object
        dt: float
        name: str = "frozen"

        def reset(self):
            pass

        def describe(self):
            return {"name": self.name}

        def compute(self, t, x, ref):
            raise KeyError("frozen")


    @dataclass(frozen=True, slots=True)
    class FrozenSlots:
        model: object
        dt: float
        name: str = field(default="frozen-slots")

        def reset(self):
            pass

        def describe(self):
            return {"name": self.name}

        def compute(self, t, x, ref):
            raise ValueError("frozen slots")
''')


@pytest.fixture(scope="module")
def laws(tmp_path_factory):
    folder = tmp_path_factory.mktemp("slots")
    (folder / "slottedlaws.py").write_text(LAWS)
    sys.path.insert(0, str(folder))
    yield "slottedlaws"
    sys.path.remove(str(folder))
    sys.modules.pop("slottedlaws", None)


def test_simulate_with_a_slotted_law_that_raises_exits_1(laws, capsys):
    code = main(["simulate", "--controller", f"{laws}:Slotted", "--params", "quanser-heli",
                 "--duration", "1", "--no-rrd"])
    out, err = capsys.readouterr()
    assert code == 1, err
    assert "internal error" not in err
    assert (f"PluginLawError: {laws}:Slotted: compute() raised RuntimeError: boom in my "
            "slotted law at t=0.5 s") in out


@pytest.mark.parametrize("law, raised", [("Frozen", "KeyError: 'frozen'"),
                                         ("FrozenSlots", "ValueError: frozen slots")])
def test_frozen_laws_are_guarded(laws, law, raised):
    ctl = make_controller(f"{laws}:{law}", PRESETS["paper"].model(), 1e-3)
    with pytest.raises(PluginLawError, match=raised):
        ctl.compute(0.0, [0.0] * 4, make_reference("paper")(0.0))


def test_the_slotted_law_is_itself_keeps_its_state_and_pickles_guarded(laws):
    import slottedlaws

    ref = make_reference("paper")(0.0)
    ctl = make_controller(f"{laws}:Slotted", PRESETS["paper"].model(), 1e-3)
    assert isinstance(ctl, slottedlaws.Slotted) and type(ctl).__name__ == "Slotted"
    assert not hasattr(ctl, "__dict__")
    ctl.compute(0.0, [0.0] * 4, ref)
    assert ctl.calls == 1
    again = pickle.loads(pickle.dumps(ctl))
    assert again.calls == 1 and again.dt == ctl.dt
    with pytest.raises(PluginLawError, match="boom in my slotted law"):
        again.compute(1.0, [0.0] * 4, ref)
