"""``rig --listen`` (and ``--rig`` / check-rig's URI) given carelessly.

Before: a bad ``--listen`` read "cannot serve on foo: unsupported MAVLink URI 'foo': ..."
(the option not named; the twin built first); an IPv6 literal (``udpin:[::1]:0``,
``tcpin:[::]:5760``, ``udpout:[::1]:14550``) read "cannot resolve '[::1]'"; ``--listen
tcp:HOST:PORT`` listened (as tcpin:) while the help only said "serve TCP".
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from _support import cli_error

BAD = [("foo", "not a MAVLink URI to serve on: expected udpin:HOST:PORT, udpout:HOST:PORT, "
               "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device"),
       ("udpin:127.0.0.1", "not a MAVLink URI to serve on: expected udpin:HOST:PORT"),
       ("udpin:127.0.0.1:99999", "not a MAVLink URI to serve on: port 99999 is out of range"),
       ("", "not a MAVLink URI to serve on: expected udpin:HOST:PORT")]


@pytest.mark.parametrize("uri, said", BAD, ids=[b[0] or "empty" for b in BAD])
def test_a_bad_listen_uri_names_the_option(uri, said, capsys):
    line = cli_error(["rig", "--listen", uri, "--duration", "0.1"], capsys)
    assert line.startswith(f"heli2dof rig: error: --listen {uri}: {said}"), line


IPV6 = [(["rig", "--listen", "udpin:[::1]:0"], "--listen udpin:[::1]:0",
         "use 127.0.0.1 (this machine) or 0.0.0.0 with --allow-remote (every interface), "
         "e.g. udpin:127.0.0.1:0"),
        (["rig", "--listen", "tcpin:[::]:5760"], "--listen tcpin:[::]:5760",
         "e.g. tcpin:127.0.0.1:5760"),
        (["rig", "--listen", "tcp:[::]:5760"], "--listen tcp:[::]:5760",
         "use 127.0.0.1 (this machine)"),
        (["rig", "--listen", "udpout:[::1]:14550"], "--listen udpout:[::1]:14550",
         "use the other end's IPv4 address or name, e.g. udpout:127.0.0.1:14550"),
        (["simulate", "--rig", "udpout:[::1]:14550", "--no-rrd"], "--rig udpout:[::1]:14550",
         "e.g. udpout:127.0.0.1:14550"),
        (["check-rig", "udpout:[::1]:14550", "--yes"], "udpout:[::1]:14550",
         "e.g. udpout:127.0.0.1:14550")]


@pytest.mark.parametrize("args, named, said", IPV6, ids=[" ".join(a[:3]) for a, *_ in IPV6])
def test_an_ipv6_literal_is_named_as_such(args, named, said, capsys):
    line = cli_error(args, capsys)
    assert line.startswith(f"heli2dof {args[0]}: error: {named}: an IPv6 address; the "
                           "MAVLink transports are IPv4 only: "), line
    assert said in line and "cannot resolve" not in line, line


def test_a_listen_error_after_parsing_names_the_option_once(capsys):
    line = cli_error(["rig", "--listen", "udpin:nosuchhost.invalid:0", "--duration", "0.1"],
                     capsys)
    assert line.startswith("heli2dof rig: error: --listen udpin:nosuchhost.invalid:0: cannot "
                           "serve on it: cannot resolve 'nosuchhost.invalid'"), line
    assert line.count("udpin:nosuchhost.invalid:0") == 1, line


def test_the_help_says_tcp_listens(capsys):
    with pytest.raises(SystemExit):
        from twin.cli.main import main

        main(["rig", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "tcp:HOST:PORT or tcpin:HOST:PORT (both listen for TCP hosts" in text
    assert "no IPv6 yet" in text


@pytest.mark.network
def test_tcp_listens_and_says_where():
    done = subprocess.run([sys.executable, "-m", "twin.cli.main", "rig", "--listen",
                           "tcp:127.0.0.1:0", "--duration", "0.3"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "heli2dof rig: serving the paper twin on tcp:127.0.0.1:" in done.stderr
