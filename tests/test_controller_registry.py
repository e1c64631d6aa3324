"""The controller registry: metadata per law, --gain / --gains, gain sets, replay restore."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from controllers import CONTROLLER_NAMES, REGISTRY, controller_entry, make_controller
from twin.cli.main import main
from twin.plant.params import PRESETS
from twin.recording.replay import load_recording, recontrol


def non_default(gains_cls: type) -> dict:
    """Every gain of a law moved off its default (a field whose default is derived stays).

    Numbers grow by a quarter (a zero becomes 0.05), flags flip, choices take the next one:
    a law added to the registry is covered without a table here.
    """
    out = {}
    for f in dataclasses.fields(gains_cls):
        kind, default = f.metadata["kind"], f.default
        if default is None:
            continue
        if kind == "bool":
            out[f.name] = not default
        elif kind == "choice":
            choices = f.metadata["choices"]
            out[f.name] = choices[(choices.index(default) + 1) % len(choices)]
        elif kind == "int":
            out[f.name] = default + 1
        else:
            value = np.asarray(default, dtype=float)
            out[f.name] = np.where(value == 0.0, 0.05, 1.25 * value).tolist()
    return out


def _options(gains: dict) -> list[str]:
    """``--gain`` options for ``gains`` (TOML values)."""
    return [arg for k, v in gains.items()
            for arg in ("--gain", f"{k}={json.dumps(v) if not isinstance(v, str) else v}")]


def test_names_labels_and_colours_come_from_one_entry_per_law():
    assert CONTROLLER_NAMES == tuple(REGISTRY)
    assert len({e.label for e in REGISTRY.values()}) == len(REGISTRY)
    assert len({e.colour for e in REGISTRY.values()}) == len(REGISTRY)
    plant = PRESETS["paper"]
    for name, entry in REGISTRY.items():
        ctl = make_controller(name, plant.model(), plant.control_period)
        assert isinstance(ctl, entry.cls) and ctl.name == name
        assert isinstance(ctl.gains, entry.gains)
        assert set(entry.gains.field_names()) <= set(ctl.describe())
    with pytest.raises(ValueError, match="unknown controller 'mpc'"):
        controller_entry("mpc")
    with pytest.raises(TypeError):
        make_controller("smc", plant.model(), plant.control_period, c1=3.0)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_restore_reads_old_recordings_from_the_described_settings(name):
    """Recordings without a ``gains`` entry: the law's keys of ``controller_settings``."""
    plant = PRESETS["quanser-heli"]
    entry = REGISTRY[name]
    ctl = entry.build(plant.model(), plant.control_period, **non_default(entry.gains))
    kwargs = entry.restore(entry, {"controller_settings": json.loads(json.dumps(
        ctl.describe()))})
    again = entry.build(plant.model(), plant.control_period, **kwargs)
    assert again.describe() == ctl.describe()


def _simulate(tmp_path: Path, name: str, *extra: str, params: str = "paper"
              ) -> tuple[int, dict, Path]:
    rrd = tmp_path / f"{name}.rrd"
    summary = tmp_path / f"{name}.json"
    code = main(["simulate", "--controller", name, "--params", params, "--duration", "0.06",
                 "--rrd", str(rrd), "--summary", str(summary), "--quiet", *extra])
    return code, json.loads(summary.read_text()), rrd


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_non_default_gains_survive_record_then_replay_controller(name, tmp_path, capsys):
    changed = non_default(REGISTRY[name].gains)
    code, summary, rrd = _simulate(tmp_path, name, *_options(changed))
    assert code == 0, summary["stop_reason"]
    asked = REGISTRY[name].gains.from_mapping(changed, source="test").as_dict()
    for key in changed:   # the run used the gains asked for
        assert summary["gains"][key] == asked[key] != REGISTRY[name].gains().as_dict()[key]
    rec = load_recording(rrd)
    assert rec.meta["gains"] == summary["gains"]
    assert rec.meta["gain_overrides"] == {k: summary["gain_overrides"][k] for k in changed}

    out = tmp_path / "recontrol.json"
    assert main(["replay", str(rrd), "--controller", name, "--summary", str(out)]) == 0
    body = json.loads(out.read_text())["recontrol"]
    assert body["steps_run"] == rec.n and body["stop_reason"] == "completed"
    assert body["max_command_difference_v"] == [0.0, 0.0]

    # the check can fail: the same law with its default gains does not reproduce the run
    stripped = dataclasses.replace(rec, meta={**rec.meta, "gains": None,
                                              "controller_settings": {}})
    default = recontrol(stripped, name)
    assert max(default.summary()["max_command_difference_v"]) > 1e-6
    capsys.readouterr()


@pytest.mark.parametrize("params, name, extra, want", [
    ("quanser-heli", "annibocc", [], "quanser-heli"),
    ("quanser-heli", "annibocc", ["--gain-set", "paper"], "paper"),
    ("paper", "annibocc", [], "paper"),
    ("quanser-heli", "lqr", [], "default"),
])
def test_gain_set_defaults_to_the_rig_and_is_named(params, name, extra, want, tmp_path,
                                                   capsys):
    code, summary, rrd = _simulate(tmp_path, name, *extra, params=params)
    assert code == 0
    assert summary["gain_set"] == want
    assert load_recording(rrd).meta["gain_set"] == want
    assert f"gain set                 {want}" in capsys.readouterr().out
    entry = REGISTRY[name]
    expected = entry.gains.from_mapping({}, source="t", base=entry.gain_sets[want]).as_dict()
    assert summary["gains"] == expected


@pytest.mark.parametrize("args, message", [
    (["--gain", "c3=1"], "--gain c3=1: annibocc has no gain 'c3'"),
    (["--gain", "gamma=fast"], "--gain gamma=fast: gamma must be a number"),
    (["--gain", "c1=[1,2,3]"], "--gain c1=[1,2,3]: c1 must be a scalar, a pair"),
    (["--gain", "gamma"], "expected KEY=VALUE"),
    (["--controller", "smc", "--gain-set", "quanser-heli"],
     "--gain-set quanser-heli: smc has the gain sets default"),
    (["--controller", "pid", "--k-a", "0.1", "0.1"], "--k-a: controller pid has no gain k_a"),
    (["--gains", "GAINS"], "GAINS: lam must be > 0"),
    (["--gains", "MISSING"], "MISSING: cannot read gains file"),
])
def test_bad_gains_exit_2_naming_key_and_file(args, message, tmp_path, capsys):
    gains = tmp_path / "bad-gains.toml"
    gains.write_text("lam = -0.3\n")
    args = [str(gains) if a == "GAINS" else str(tmp_path / "none.toml") if a == "MISSING"
            else a for a in args]
    message = message.replace("GAINS", str(gains)).replace("MISSING",
                                                         str(tmp_path / "none.toml"))
    code = main(["simulate", "--duration", "0.01", "--no-rrd", "--quiet", *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("heli2dof simulate: error: ") and message in err, err
    assert "Traceback" not in err


def test_gains_file_then_gain_options_apply_in_order(tmp_path, capsys):
    gains = tmp_path / "tuned.toml"
    gains.write_text("c1 = [40.0, 7.071]\nlam = 0.3\n")
    code, summary, _ = _simulate(tmp_path, "annibocc", "--gains", str(gains),
                                 "--gain", "lam=0.25")
    assert code == 0
    assert summary["gains"]["c1"] == [40.0, 7.071] and summary["gains"]["lam"] == 0.25
    assert summary["gain_overrides"] == {"c1": [40.0, 7.071], "lam": 0.25}
    assert "gain set                 paper + c1=[40.0, 7.071], lam=0.25" in \
        capsys.readouterr().out


@pytest.mark.parametrize("name", [n for n, e in REGISTRY.items() if e.batch is not None])
def test_each_batched_form_matches_its_single_rig_law(name):
    """The registry's batched form of a law gives each rig the single law's command."""
    from controllers import PaperSinusoid

    plant = PRESETS["quanser-heli"]
    entry = REGISTRY[name]
    if entry.batch is None:
        pytest.skip(f"{name} has no batched form")
    gains = non_default(entry.gains)
    n = 3
    batch = entry.build_batch(plant.model(), plant.control_period, n, **gains)
    singles = [entry.build(plant.model(), plant.control_period, **gains) for _ in range(n)]
    ref = PaperSinusoid()
    rng = np.random.default_rng(4)
    for k in range(20):
        r = ref(k * plant.control_period)
        x = np.concatenate([r.y_d + rng.uniform(-0.02, 0.02, (n, 2)),
                            rng.normal(0.0, 0.1, (n, 2))], axis=1)
        u = batch.compute(k * plant.control_period, x, r).u_d
        for i, single in enumerate(singles):
            np.testing.assert_allclose(u[i], single.compute(k * plant.control_period, x[i],
                                                            r).u_d, rtol=1e-12, atol=1e-12)
