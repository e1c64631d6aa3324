"""A plugin law that raises, returns the wrong thing, or fails in reset / describe: the run
stops safely and names the law, the method and the error; heli2dof does not call it a bug
of its own.

Before: ``validate --controller mylaws:Raises`` (a RuntimeError in compute at 0.5 s) and a
compute that returned a bare array or None were "internal error ... (a bug: please report
it)", exit 70, the run's summary not written.
"""

from __future__ import annotations

import json
import pickle
import sys
import textwrap

import pytest

from controllers.errors import ConstraintBreach, ControllerError
from controllers.plugins import PluginLawError
from controllers.registry import make_controller
from twin.cli.main import main
from twin.plant.params import PRESETS

LAWS = textwrap.dedent('''
    import numpy as np
    from controllers.base import ControlOutput, check_dt, state_floats
    from controllers.errors import ConstraintBreach


    class Base:
        name = "faulty"

        def __init__(self, model, dt, **gains):
            self.model, self.dt = model, check_dt(dt)

        def reset(self):
            pass

        def describe(self):
            return {"name": self.name, "dt": self.dt}

        def compute(self, t, x, ref):
            th, ps, thd, psd = state_floats(x, self.name, t)
            return ControlOutput(np.array([-50.0 * thd, -20.0 * psd]), {})


    class Raises(Base):
        def compute(self, t, x, ref):
            if t >= 0.5:
                raise RuntimeError("boom in my law")
            return super().compute(t, x, ref)


    class KeyErr(Base):
        def compute(self, t, x, ref):
            return {}["missing"]


    class Bare(Base):
        def compute(self, t, x, ref):
            return np.zeros(2)


    class Nothing(Base):
        def compute(self, t, x, ref):
            return None


    class OwnError(Base):
        def compute(self, t, x, ref):
            raise ConstraintBreach(0, 0.2, 0.1, t)


    class ResetRaises(Base):
        def reset(self):
            raise RuntimeError("reset boom")
''')


@pytest.fixture(scope="module")
def laws(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plug")
    (folder / "faultylaws.py").write_text(LAWS)
    sys.path.insert(0, str(folder))
    yield "faultylaws"
    sys.path.remove(str(folder))
    sys.modules.pop("faultylaws", None)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    rrd = tmp_path_factory.mktemp("log") / "pid.rrd"
    assert main(["simulate", "--controller", "pid", "--params", "quanser-heli",
                 "--duration", "2.5", "--rrd", str(rrd), "--quiet"]) in (0, 1)
    return rrd


@pytest.mark.parametrize("law, says", [
    ("Raises", "compute() raised RuntimeError: boom in my law at t=0.5 s"),
    ("KeyErr", "compute() raised KeyError: 'missing' at t=0 s"),
    ("Bare", "compute() returned ndarray, not a controllers.base.ControlOutput"),
    ("Nothing", "compute() returned NoneType, not a controllers.base.ControlOutput"),
])
def test_validate_stops_the_run_and_names_the_law(laws, log, tmp_path, capsys, law, says):
    out = tmp_path / "v.json"
    code = main(["validate", str(log), "--params", "quanser-heli", "--controller",
                 f"{laws}:{law}", "--summary", str(out)])
    err = capsys.readouterr().err
    assert code == 1, err                                # a run that did not complete
    assert "internal error" not in err and "Traceback" not in err
    summary = json.loads(out.read_text())                # nothing lost: the summary written
    assert summary["twin"]["stopped_early"] is True
    assert f"PluginLawError: {laws}:{law}: {says}" in summary["twin"]["stop_reason"]


def test_simulate_too(laws, capsys):
    code = main(["simulate", "--controller", f"{laws}:Raises", "--params", "quanser-heli",
                 "--duration", "1", "--no-rrd"])
    out, err = capsys.readouterr()
    assert code == 1 and "internal error" not in err
    assert f"stop                     PluginLawError: {laws}:Raises: compute() raised " \
        "RuntimeError: boom in my law at t=0.5 s" in out


def test_the_laws_own_error_passes_unchanged_and_the_cause_is_kept(laws):
    from controllers.references import make_reference

    model = PRESETS["paper"].model()
    own = make_controller(f"{laws}:OwnError", model, 1e-3)
    ref = make_reference("paper")(0.0)
    with pytest.raises(ControllerError) as caught:
        own.compute(0.0, [0.0] * 4, ref)
    assert type(caught.value) is ConstraintBreach and caught.value.axis == 0
    raises = make_controller(f"{laws}:Raises", model, 1e-3)
    with pytest.raises(PluginLawError) as caught:
        raises.compute(1.0, [0.0] * 4, ref)
    assert isinstance(caught.value.__cause__, RuntimeError)   # --debug's traceback
    assert type(raises).__name__ == "Raises"                   # the law itself, not a proxy
    again = pickle.loads(pickle.dumps(raises))                 # still picklable
    with pytest.raises(PluginLawError):
        again.compute(1.0, [0.0] * 4, ref)


def test_a_reset_that_raises_is_one_error_line(laws, log, capsys):
    code = main(["validate", str(log), "--params", "quanser-heli", "--controller",
                 f"{laws}:ResetRaises"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"heli2dof validate: error: {laws}:ResetRaises: reset() raised "
                      "RuntimeError: reset boom")
