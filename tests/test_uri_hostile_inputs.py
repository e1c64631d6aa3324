"""Rig URIs and signing key files a careless or hostile user hands the CLI: each refused in
one error line with exit status 2, in its own process (a read that never ends would
otherwise hang the test rather than fail it)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from twin.hal.loopback import HELI2DOF
from twin.hal.mavlink.signing import MAX_KEY_FILE_BYTES


def _heli2dof(args: list[str], cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", HELI2DOF, *args], capture_output=True,
                          text=True, timeout=60, cwd=cwd)


def _one_error(r: subprocess.CompletedProcess, command: str) -> str:
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stderr[-1000:])
    assert "Traceback" not in r.stderr and len(err) == 1, r.stderr
    assert err[0].startswith(f"heli2dof {command}: error: "), err
    return err[0]


@pytest.mark.parametrize("kind", ["fifo", "device", "huge"])
@pytest.mark.parametrize("how", ["option", "uri"])
def test_a_key_file_that_is_no_file_or_too_long_is_refused_at_once(tmp_path, kind, how) -> None:
    """A FIFO blocked the key read for ever, /dev/zero read without end (the process
    grew until it was killed); now the key file must be a regular file of at most
    MAX_KEY_FILE_BYTES (64 hex digits, 32 bytes or a passphrase)."""
    if kind == "fifo":
        key = tmp_path / "key.fifo"
        os.mkfifo(key)
        says = "not a regular file"
    elif kind == "device":
        key, says = "/dev/zero", "not a regular file"
    else:
        key = tmp_path / "big.key"
        key.write_bytes(b"x" * (MAX_KEY_FILE_BYTES + 1))
        says = f"longer than {MAX_KEY_FILE_BYTES} bytes"
    uri = "udpout:127.0.0.1:9"
    args = (["simulate", "--rig", uri, "--signing-key-file", str(key)] if how == "option"
            else ["simulate", "--rig", f"{uri}?signing_key_file={key}"])
    line = _one_error(_heli2dof([*args, "--duration", "0.1", "--no-rrd"], tmp_path),
                      "simulate")
    assert says in line and str(key) in line, line
    rig = _heli2dof(["rig", "--listen", "udpin:127.0.0.1:0", "--signing-key-file", str(key),
                     "--duration", "0.1"], tmp_path)
    assert says in _one_error(rig, "rig")


def test_a_passphrase_file_at_the_limit_is_still_a_key(tmp_path) -> None:
    from twin.hal.mavlink.signing import load_signing_key

    key = tmp_path / "phrase.key"
    key.write_bytes(b"p" * MAX_KEY_FILE_BYTES)
    assert len(load_signing_key(key)) == 32


def test_a_uri_option_given_twice_is_refused(tmp_path) -> None:
    """``?link_timeout=1&link_timeout=2`` used to take the last silently."""
    r = _heli2dof(["simulate", "--rig", "udpout:127.0.0.1:9?link_timeout=1&link_timeout=2",
                   "--duration", "0.1", "--no-rrd"], tmp_path)
    assert "option 'link_timeout' given 2 times" in _one_error(r, "simulate")
