"""The suite leaves no trace: each test runs in its own directory, and rerun's usage
analytics are off for every process the tests start (see conftest.py)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from twin import SimulationUnstable, Twin

ROOT = Path(__file__).resolve().parent.parent


def test_mujoco_log_lands_in_the_test_directory(tmp_path):
    tw = Twin("paper", backlash=False)
    tw.data.qvel[:] = 1e200          # MuJoCo warns, and logs the warning to MUJOCO_LOG.TXT
    with pytest.raises(SimulationUnstable):
        tw.step([0.0, 0.0])
    assert Path.cwd() == tmp_path != ROOT
    assert (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_rerun_analytics_are_off_for_subprocesses():
    rerun = shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun CLI is not on PATH")
    out = subprocess.run([rerun, "analytics", "config"], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    config = json.loads(out[out.index("{"):])
    assert config["analytics_enabled"] is False
    assert not config["config_file_path"].startswith(str(Path.home() / ".config"))
