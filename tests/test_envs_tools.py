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
