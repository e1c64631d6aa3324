"""Loss-tolerant lockstep: through a relay that drops, delays, duplicates and reorders
datagrams, every step runs exactly once and the run equals sim: bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _mavlink_support import max_diff, paper_run

from twin.hal import LinkLost
from twin.hal.loopback import LinkFaults, UdpRelay, serve_in_thread

pytestmark = pytest.mark.network

DURATION_S = 0.5


@pytest.fixture(scope="module")
def sim_run():
    return paper_run("sim:", DURATION_S)


@pytest.mark.parametrize("faults", [
    LinkFaults(drop=0.05),
    LinkFaults(duplicate=0.1, reorder=0.1),
    LinkFaults(drop=0.02, delay=0.001, duplicate=0.05, reorder=0.05),
], ids=["drop5", "dup-reorder", "mixed"])
def test_lockstep_through_faults_each_way_equals_sim(sim_run, faults, record_property) -> None:
    with serve_in_thread("paper", lockstep=True) as server, \
            UdpRelay(server.address, to_rig=faults, to_host=faults, seed=3) as relay:
        run = paper_run(relay.uri, DURATION_S)
        steps, cached = server.stats.steps, server.stats.answered_from_cache
        counts = dict(relay.counts)
    assert not run.stopped_early, run.stop_reason
    assert steps == DURATION_S * 1000  # never stepped twice, whatever was resent
    d = max_diff(sim_run, run)
    record_property("relay", json.dumps({**counts, "answered_from_cache": cached}))
    assert d == {"state": 0.0, "true_state": 0.0, "tau": 0.0, "u_sent": 0.0, "t": 0.0}
    assert np.array_equal(run.log.seq[:run.log.n], np.arange(run.log.n))
    if faults.drop:
        assert counts["dropped"] > 0 and cached > 0


def test_twenty_percent_loss_completes_or_stops_with_a_clear_reason(sim_run) -> None:
    f = LinkFaults(drop=0.2)
    with serve_in_thread("paper", lockstep=True) as server, \
            UdpRelay(server.address, to_rig=f, to_host=f, seed=4) as relay:
        uri = relay.uri
        run = paper_run(uri, 0.3)
    if run.stopped_early:
        assert isinstance(run.error, LinkLost) and uri in run.stop_reason, run.stop_reason
    else:
        n = run.log.n
        assert np.array_equal(run.log.state_true[:n], sim_run.log.state_true[:n])


def test_a_cut_lockstep_link_stops_after_the_link_timeout() -> None:
    with serve_in_thread("paper", lockstep=True) as server, \
            UdpRelay(server.address) as relay:
        import threading
        t = threading.Timer(0.3, relay.cut)
        t.start()
        run = paper_run(relay.uri, 60.0, link_timeout=0.5)
        t.cancel()
    assert run.stopped_early and isinstance(run.error, LinkLost)
    assert "--link-timeout" in run.stop_reason
