"""The ``quanser:`` channel map refuses channel numbers a board cannot have and a channel
named twice, when the URI or map file is read (before any board is opened): a negative
encoder channel reached the HIL call as an OverflowError (an internal error, exit 70),
and pitch and yaw on one analog output would drive each motor with the other's voltage."""

from __future__ import annotations

import pytest
from _support import cli_error

from twin.hal import RigError, open_rig
from twin.hal.quanser_maps import load_map

BASE = "quanser:q8_usb:0?preset=quanser-aero&counts=2048,2048"


@pytest.mark.parametrize("option,field,says", [
    ("encoders=-1,1", "encoder_channels", "must be channel numbers"),
    ("encoders=0,4294967296", "encoder_channels", "must be channel numbers"),
    ("encoders=0,0", "encoder_channels", "names a channel twice"),
    ("encoders=0,1&analog=1,1", "analog_channels", "names a channel twice"),
    ("encoders=0,1&analog=-2,1", "analog_channels", "must be channel numbers"),
    ("encoders=0,1&enable=3,3", "enable_channels", "names a channel twice"),
    ("encoders=0,1&tach=5,5", "tach_channels", "names a channel twice"),
])
def test_a_channel_a_board_cannot_have_or_named_twice_is_refused(capsys, option, field,
                                                                  says) -> None:
    uri = f"{BASE}&{option}"
    with pytest.raises(RigError, match=f"{field} {says}"):
        open_rig(uri)
    line = cli_error(["simulate", "--rig", uri, "--params", "quanser-aero", "--duration",
                      "0.1", "--no-rrd"], capsys)
    assert f"{field} {says}" in line, line


@pytest.mark.parametrize("value", ["[0, 0]", "[-1, 2]", "[0.5, 1]", "[true, false]"])
def test_a_map_file_with_such_channels_is_refused_naming_the_file(tmp_path, value) -> None:
    f = tmp_path / "rig.toml"
    f.write_text(f"[quanser]\nencoder_channels = {value}\n")
    with pytest.raises(RigError, match=r"rig\.toml.*encoder_channels"):
        load_map(f, open_rig("quanser:aero@0").qmap)


@pytest.mark.parametrize("line,says", [
    ("rest_pose = [nan, 0.0]", "rest_pose must be"),          # was: 'non-finite state'
    ("rest_pose = [1e308, 0.0]", "rest_pose must be"),        # was: a 300-digit pitch
    ("rest_pose = [0.0]", "rest_pose must be"),
    ("tach_counts_per_rev = 1e308", "must be integers"),      # was: accepted, ran
    ("counts_per_rev = [2048.0, 4096]", "must be integers"),
])
def test_a_map_file_with_a_rest_pose_or_counts_that_cannot_be_is_refused(tmp_path, line,
                                                                         says) -> None:
    f = tmp_path / "rig.toml"
    f.write_text(f"[quanser]\n{line}\n")
    with pytest.raises(RigError, match=rf"rig\.toml.*{says}"):
        load_map(f, open_rig("quanser:aero@0").qmap)
