"""The environment's tool, ``tools/env_baselines.py``, as a careless user meets it: a bad
option or file is one error line and exit status 2, before any episode runs, never a
traceback after minutes of baselines."""

from __future__ import annotations

import pytest

pytest.importorskip("gymnasium")

from _support import load_tool  # noqa: E402


@pytest.mark.parametrize("args, says", [
    (["--episodes", "0"], "--episodes: must be an integer >= 1"),   # was a numpy traceback
    (["--episodes", "-2"], "--episodes: must be an integer >= 1"),
    (["--episode-s", "-1"], "--episode-s: must be > 0"),
    (["--episode-s", "nan"], "--episode-s: must be finite"),
    (["--policy-frame-skip", "0"], "--policy-frame-skip: must be an integer >= 1"),
    (["--seed", "-1"], "--seed: must be an integer >= 0"),
    (["--param-noise", "5"], "param_noise must be in [0, 1)"),
    (["--params", "papr"], "unknown parameter set 'papr'"),
    (["--policy", "no such policy.zip"], "--policy no such policy.zip: no such file"),
])
def test_a_careless_option_is_one_error_line_before_any_episode(args, says, capsys) -> None:
    tool = load_tool("env_baselines")
    with pytest.raises(SystemExit) as exit_:
        tool.main(args)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert exit_.value.code == 2, err
    assert out == "" and len(lines) == 1 and lines[0].startswith("env_baselines: error: ")
    assert says in lines[0] and "Traceback" not in err


@pytest.mark.parametrize("args, says", [
    (["--out", "{file}/policy.zip"], "--out {file}/policy.zip: cannot write there"),
    (["--out", "{toml}"], "--out {toml}: must end in .zip"),
    (["--out", "{fake_zip}"], "is not a zip file"),
    (["--minutes", "nan"], "--minutes: must be finite"),
    (["--minutes", "0"], "--minutes: must be > 0"),
    (["--max-steps", "0"], "--max-steps: must be an integer >= 1"),
    (["--n-envs", "0"], "--n-envs: must be an integer >= 1"),
])
def test_training_refuses_a_careless_option_before_it_trains(args, says, tmp_path,
                                                            capsys) -> None:
    """``--out`` under a file, or over a file that is not a policy, failed only when the
    trained policy was saved, after ``--minutes`` of training: the policy was lost. The
    options are checked before torch is imported (these run without it)."""
    (tmp_path / "a_file").write_text("not a folder\n")
    (tmp_path / "rig.toml").write_text("Jp = 0.02\n")
    (tmp_path / "log.zip").write_text("time,pitch\n")
    names = {"file": tmp_path / "a_file", "toml": tmp_path / "rig.toml",
             "fake_zip": tmp_path / "log.zip"}
    args = [a.format(**names) for a in args]
    tool = load_tool("train_policy")
    with pytest.raises(SystemExit) as exit_:
        tool.main(args)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert exit_.value.code == 2, err
    assert len(lines) == 1 and lines[0].startswith("train_policy: error: "), err
    assert says.format(**names) in lines[0]
    assert (tmp_path / "log.zip").read_text() == "time,pitch\n"
