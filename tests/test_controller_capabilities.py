"""A law's capabilities are declared in its registry entry, not probed on an instance.

Issue 22 item 4, the law half: ``ControllerEntry.constraint_bound`` names the gain that is the
law's output-error bound; :func:`controllers.registry.constraint_bound` reads it for a built
controller (built-in, batched or plugin).
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers import plugins
from controllers.registry import REGISTRY, constraint_bound, law_entry
from twin.plant.params import PRESETS


@pytest.fixture
def model():
    return PRESETS["paper"].model()


def test_only_annibocc_declares_a_bound():
    declared = {name: e.constraint_bound for name, e in REGISTRY.items()}
    assert declared == {"annibocc": "k_a", "smc": None, "lqr": None, "pid": None,
                        "excitation": None}


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_built_laws_report_their_declared_bound(model, name):
    entry = REGISTRY[name]
    gains = {"k_a": (0.2, 0.15)} if entry.constraint_bound else {}
    single = entry.build(model, 0.001, **gains)
    assert law_entry(single) is entry
    laws = [single]
    if entry.batch is not None:
        batch = entry.build_batch(model, 0.001, 3, **gains)
        assert law_entry(batch) is entry
        laws.append(batch)
    for law in laws:
        bound = constraint_bound(law)
        if entry.constraint_bound is None:
            assert bound is None
        else:
            np.testing.assert_array_equal(bound, [0.2, 0.15])


def test_bound_of_reads_gains_or_a_mapping():
    entry = REGISTRY["annibocc"]
    np.testing.assert_array_equal(entry.bound_of(entry.gains()), [0.1, 0.1])
    np.testing.assert_array_equal(entry.bound_of({"k_a": 0.3}), [0.3, 0.3])
    assert entry.bound_of({}) is None and REGISTRY["pid"].bound_of({"k_a": 1}) is None


def test_an_entry_refuses_a_bound_that_is_no_gain():
    entry = REGISTRY["pid"]
    with pytest.raises(ValueError, match="constraint_bound 'k_a' is not one of its gains"):
        type(entry)(name="x", cls=entry.cls, label="x", colour="k", gains=entry.gains,
                    summary="x", constraint_bound="k_a")


_PLUGIN = """
from dataclasses import dataclass
from typing import Any
import numpy as np
from controllers.base import ControlOutput
from controllers.gains import Gains, gain

@dataclass(frozen=True, eq=False)
class BoundGains(Gains):
    bound: Any = gain((0.05, 0.07), "pair", unit="rad", doc="bound", positive=True)

class Bounded:
    name = "bounded"
    gains_class = BoundGains
    constraint_bound = {bound!r}
    def __init__(self, model, dt, **gains):
        self.dt, self.gains = dt, BoundGains(**gains)
    def reset(self):
        pass
    def compute(self, t, x, ref):
        return ControlOutput(np.zeros(2))
    def describe(self):
        return {{"name": self.name, **self.gains.as_dict()}}
"""


def test_a_plugin_declares_its_bound_as_a_class_attribute(tmp_path, monkeypatch, model):
    (tmp_path / "bound_law.py").write_text(_PLUGIN.format(bound="bound"))
    (tmp_path / "bad_bound_law.py").write_text(_PLUGIN.format(bound="k_a"))
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins._CACHE.clear()
    entry = plugins.load_plugin("bound_law:Bounded")
    assert entry.constraint_bound == "bound"
    law = entry.build(model, 0.001, bound=0.2)
    np.testing.assert_array_equal(constraint_bound(law), [0.2, 0.2])
    np.testing.assert_array_equal(constraint_bound(entry.build_batch(model, 0.001, 2)),
                                  [0.05, 0.07])
    with pytest.raises(plugins.PluginError, match="constraint_bound 'k_a' is not one of"):
        plugins.load_plugin("bad_bound_law:Bounded")
    plugins._CACHE.clear()


def test_gains_of_is_the_declared_gains_or_none(tmp_path, monkeypatch, model):
    for name, entry in REGISTRY.items():
        law = entry.build(model, 0.001)
        assert entry.gains_of(law) is law.gains and isinstance(law.gains, entry.gains), name
    (tmp_path / "bare_law2.py").write_text(
        "import numpy as np\n"
        "from controllers.base import ControlOutput\n"
        "class Zero:\n"
        "    name = 'zero'\n"
        "    def __init__(self, model, dt):\n"
        "        self.dt = dt\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def compute(self, t, x, ref):\n"
        "        return ControlOutput(np.zeros(2))\n"
        "    def describe(self):\n"
        "        return {'name': self.name}\n")
    (tmp_path / "no_gains_attr.py").write_text(
        _PLUGIN.format(bound=None).replace("self.dt, self.gains = dt, BoundGains(**gains)",
                                           "self.dt = dt"))
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins._CACHE.clear()
    bare = plugins.load_plugin("bare_law2:Zero")
    assert bare.gains_of(bare.build(model, 0.001)) is None
    assert bare.build_batch(model, 0.001, 2).gains is None
    assert constraint_bound(bare.build(model, 0.001)) is None
    lax = plugins.load_plugin("no_gains_attr:Bounded")
    with pytest.raises(plugins.PluginError, match="declares gains_class BoundGains, but its "
                                                  "instance holds no BoundGains as .gains"):
        lax.build(model, 0.001)
    with pytest.raises(plugins.PluginError, match="holds no BoundGains"):
        lax.build_batch(model, 0.001, 2)
    plugins._CACHE.clear()
