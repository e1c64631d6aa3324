"""The physical structure's glue before each physics step (``twin.plant.glue``): one
implementation for ``Twin``, ``BatchTwin`` and calibrate's log simulator, whose paths (numba's
compilation, the interpreted one-rig call on memoryviews, the batch's numpy calls) write the
same floats."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from twin.plant.glue import AVAILABLE, StepGlue, rows_glue, set_air_ctrl
from twin.plant.model_builder import ModelIndex, build_model
from twin.plant.params import PRESETS

AERO = PRESETS["quanser-aero"]
COMPILED = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed (the fast extra)")


def _states(model: mujoco.MjModel, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random (qpos, qvel) rows: followers inside and beyond the clamp, both spin
    directions, and a NaN follower and speed (kept by every path)."""
    rng = np.random.default_rng(seed)
    qpos = rng.uniform(-30.0, 30.0, (n, model.nq))
    qvel = rng.uniform(-400.0, 400.0, (n, model.nv))
    qpos[3, :] = np.nan
    qvel[5, :] = np.nan
    return qpos, qvel


def _reference(idx: ModelIndex, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray,
               vmax: np.ndarray) -> None:
    """The glue as the twin wrote it before the one module: numpy column by column."""
    for c in range(2):
        t = qpos[:, idx.drive[c]] + qpos[:, idx.slack[c]]
        ctrl[:, idx.motor[c]] = np.minimum(np.maximum(t, -vmax[:, c]), vmax[:, c])
    for k in range(2):
        w = qvel[:, idx.spin[k]]
        a = w * np.abs(w)
        ctrl[:, idx.aero[2 * k]] = a
        ctrl[:, idx.aero[2 * k + 1]] = a
        ctrl[:, idx.reverse[k]] = np.minimum(a, 0.0)
        v = qvel[:, idx.dof[k]]
        ctrl[:, idx.air[k]] = v * np.abs(v)


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=COMPILED)])
def test_every_path_writes_the_reference_floats(compiled) -> None:
    model = build_model(AERO)
    idx = ModelIndex.of(model)
    qpos, qvel = _states(model, 40)
    vmax = np.tile([12.0, 9.0], (40, 1))
    vmax[7] = np.inf                            # a rig without limits
    want = np.zeros((40, model.nu))
    _reference(idx, qpos, qvel, want, vmax)
    glue = StepGlue(idx, vmax, compiled=compiled)
    ctrl = np.zeros_like(want)
    glue(qpos, qvel, ctrl)                      # the batch's path
    assert np.array_equal(ctrl, want, equal_nan=True)
    d = mujoco.MjData(model)
    for i in range(40):                         # one rig's path, as Twin.step calls it
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], 0.0
        StepGlue(idx, vmax[i], compiled=compiled).rig(d)()
        assert np.array_equal(d.ctrl, want[i], equal_nan=True)


def test_the_air_ctrls_alone_leave_the_motors() -> None:
    model = build_model(AERO)
    idx = ModelIndex.of(model)
    qpos, qvel = _states(model, 6, seed=1)
    want = np.full((6, model.nu), 7.0)
    _reference(idx, qpos, qvel, want, np.full((6, 2), np.inf))
    want[:, list(idx.motor)] = 7.0
    ctrl = np.full_like(want, 7.0)
    set_air_ctrl(idx, qvel, ctrl)
    assert np.array_equal(ctrl, want, equal_nan=True)
    one = np.full(model.nu, 7.0)
    set_air_ctrl(idx, qvel[0], one)
    assert np.array_equal(one, want[0])


def test_the_ideal_structure_has_the_follower_clamp_only() -> None:
    model = build_model(PRESETS["quanser-heli"])
    idx = ModelIndex.of(model)
    glue = StepGlue(idx, np.array([24.0, 15.0]), compiled=False)
    d = mujoco.MjData(model)
    d.qpos[list(idx.drive)] = (30.0, -1.0)
    glue.rig(d)()
    assert d.ctrl[idx.motor[0]] == 24.0 and d.ctrl[idx.motor[1]] == -1.0
    assert np.count_nonzero(d.ctrl) == 2


def test_the_interpreted_glue_is_the_compiled_function() -> None:
    """Numba compiles :func:`rows_glue` itself: there is no second copy of the arithmetic."""
    if AVAILABLE:
        from twin.plant import glue

        assert glue._rows_compiled.py_func is rows_glue


@COMPILED
def test_the_glue_as_mujoco_s_control_callback_writes_the_reference_floats() -> None:
    """:class:`StepCallback`: the compiled glue inside ``mj_forward`` (after the velocity
    stage, before the actuators) writes what the glue before the step writes, from the
    same state; off again on leaving, and it refuses a second callback."""
    from twin.plant.glue import StepCallback

    model = build_model(AERO)
    idx = ModelIndex.of(model)
    qpos, qvel = _states(model, 12, seed=1)
    qpos[:, list(idx.qpos)] = 0.1               # finite angles: forward must run
    vmax = np.tile([12.0, 9.0], (12, 1))
    want = np.zeros((12, model.nu))
    _reference(idx, qpos, qvel, want, vmax)
    d = mujoco.MjData(model)
    with StepCallback(idx, vmax[0], d):
        with pytest.raises(RuntimeError, match="another mjcb_control"):
            StepCallback(idx, vmax[0], d).__enter__()
        for i in (0, 1, 2, 4, 6, 11):               # no NaN row: mj_forward would reset
            d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], 0.0
            mujoco.mj_forward(model, d)
            assert np.array_equal(d.ctrl, want[i])
    assert mujoco.get_mjcb_control() is None
    d.ctrl[:] = 0.0
    mujoco.mj_forward(model, d)                     # disarmed: nothing written
    assert not d.ctrl.any()


def _free_steps(model: mujoco.MjModel, n: int) -> tuple[np.ndarray, ...]:
    """``n`` steps of ``model`` from a tilted start with its ctrls set: the state and the
    ctrls after them (a model the glue was not built for)."""
    d = mujoco.MjData(model)
    d.qpos[:] = 0.2
    d.qvel[:] = 1.5
    d.ctrl[:] = np.linspace(0.5, 2.0, model.nu)
    for _ in range(n):
        mujoco.mj_step(model, d)
    return d.qpos.copy(), d.qvel.copy(), d.ctrl.copy()


@COMPILED
def test_another_model_stepped_while_armed_is_left_untouched() -> None:
    """``mjcb_control`` is the process's: a model of other sizes stepped while the
    callback is armed, here and in another thread, keeps its ctrls and its floats."""
    import threading

    from twin.plant.glue import StepCallback

    aero, other = build_model(AERO), build_model(PRESETS["paper"])
    assert (other.nq, other.nv, other.nu) != (aero.nq, aero.nv, aero.nu)
    want = _free_steps(other, 200)
    got: list[tuple[np.ndarray, ...]] = []
    with StepCallback(ModelIndex.of(aero), np.array([12.0, 9.0]), mujoco.MjData(aero)):
        got.append(_free_steps(other, 200))
        thread = threading.Thread(target=lambda: got.append(_free_steps(other, 200)))
        thread.start()
        thread.join()
    assert len(got) == 2
    for run in got:
        for a, b in zip(run, want, strict=True):
            assert np.array_equal(a, b)


@COMPILED
def test_construction_refuses_a_model_of_another_layout(monkeypatch) -> None:
    """The callback tells models apart by the ``mjModel``'s first words (``nq, nv, nu``
    in MuJoCo 4.2): where they are not those sizes, it refuses to be built; so does a
    ``mjData`` whose array pointers are not found, and that search stops at its bound."""
    from twin.plant import glue

    model = build_model(AERO)
    idx, vmax, d = ModelIndex.of(model), np.array([12.0, 9.0]), mujoco.MjData(model)
    read = glue._read_words

    def shifted(address: int, start: int, count: int) -> np.ndarray:
        words = read(address, start, count)
        return words[::-1].copy() if address == model._address else words

    monkeypatch.setattr(glue, "_read_words", shifted)
    with pytest.raises(glue.StructLayoutError, match="not nq, nv, nu"):
        glue.StepCallback(idx, vmax, d)
    counts: list[int] = []

    def blank(address: int, start: int, count: int) -> np.ndarray:
        counts.append(count)
        return np.zeros(count, dtype=np.int64)

    monkeypatch.setattr(glue, "_check_model", lambda m: (m.nq, m.nv, m.nu))
    monkeypatch.setattr(glue, "_read_words", blank)
    monkeypatch.setattr(glue, "_known_offsets", None)           # the search itself
    with pytest.raises(glue.StructLayoutError, match=r"mjData\.qpos, mjData\.qvel, mjData"):
        glue.StepCallback(idx, vmax, d)
    assert sum(counts) == glue._DATA_WORDS and max(counts) <= glue._SCAN_CHUNK


@COMPILED
def test_the_struct_is_read_no_further_than_the_pointers(monkeypatch) -> None:
    """The ``mjData`` struct is far smaller than the search's bound: it is read in chunks
    and no further than the one holding the last pointer, and the offsets found hold the
    arrays' addresses; for the next ``mjData`` the three words at those offsets only."""
    from twin.plant import glue

    model = build_model(AERO)
    d = mujoco.MjData(model)
    read, spans = glue._read_words, []

    def spy(address: int, start: int, count: int) -> np.ndarray:
        if address == d._address:
            spans.append((start, count))
        return read(address, start, count)

    monkeypatch.setattr(glue, "_read_words", spy)
    monkeypatch.setattr(glue, "_known_offsets", None)
    cb = glue.StepCallback(ModelIndex.of(model), np.array([12.0, 9.0]), d)
    last = max(cb.offsets)
    assert spans and max(c for _, c in spans) <= glue._SCAN_CHUNK
    assert 8 * sum(c for _, c in spans) <= 8 * (last + glue._SCAN_CHUNK)
    assert spans[-1][0] <= last < spans[-1][0] + spans[-1][1]
    words = read(d._address, 0, last + 1)
    assert [int(words[o]) for o in cb.offsets] == [
        d.qpos.ctypes.data, d.qvel.ctypes.data, d.ctrl.ctypes.data]
    spans.clear()
    d = mujoco.MjData(build_model(PRESETS["paper"]))            # another model's data
    again = glue.StepCallback(ModelIndex.of(model), np.array([12.0, 9.0]), d)
    assert again.offsets == cb.offsets and spans == [(o, 1) for o in cb.offsets]
