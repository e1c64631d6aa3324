"""A session binds the rig to the host that armed it: a second host is refused with a
clear error and the first host's run is untouched; the host pins its rig and stops on
everything the rig reports."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest
from _mavlink_support import NONCE, arm, client, controls_frame, max_diff, paper_run
from _support import wait_until

from twin.cli.main import main as heli2dof
from twin.hal import Envelope, RigBusy, RigStopped, open_rig
from twin.hal.loopback import serve_in_thread
from twin.hal.mavlink.host import MavlinkRig
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.server import RigServer
from twin.plant.params import load_params

pytestmark = pytest.mark.network


@pytest.fixture(scope="module")
def sim_run():
    return paper_run("sim:", 1.0)


def test_a_second_host_is_refused_and_the_first_equals_sim(capsys) -> None:
    # the first run is long enough (lockstep runs at thousands of steps/s) to be still
    # running when the second host, a whole CLI start later, tries to arm
    sim_run = paper_run("sim:", 5.0)
    with serve_in_thread("paper", lockstep=True) as server:
        uri = f"udpout:127.0.0.1:{server.address[1]}"
        first: dict = {}
        t = threading.Thread(target=lambda: first.update(run=paper_run(uri, 5.0)))
        t.start()
        assert wait_until(lambda: server.twin.steps > 50)
        # the same default MAVLink ids (255/190), another endpoint: the CLI's second host
        rc = heli2dof(["simulate", "--rig", uri, "--duration", "1", "--no-rrd", "--quiet"])
        err = capsys.readouterr().err
        t.join(30.0)
        refused = dict(server.stats.refused)
    assert rc == 2
    assert f"heli2dof simulate: error: rig {uri} is in use by another host" in err
    assert refused.get("arm from another host", 0) >= 1
    run = first["run"]
    assert not run.stopped_early, run.stop_reason
    d = max_diff(sim_run, run)
    assert d["state"] <= 1e-9 and d["true_state"] <= 1e-9


def test_another_hosts_commands_are_refused_while_armed() -> None:
    """Free-running: a stranger with the owner's ids, from another socket, cannot move the
    motors, arm, or disarm; each refusal is counted and answered."""
    with serve_in_thread("paper", lockstep=False) as server:
        port = server.address[1]
        owner, stranger = client(port), client(port)
        assert arm(owner)[0] == mavlink2.MAV_RESULT_ACCEPTED
        owner.send_raw(controls_frame(owner, (0.0, 0.0), flags=0))
        seen: list = []
        res, progress = arm(stranger, seen=seen)
        assert res == mavlink2.MAV_RESULT_DENIED and progress == 1  # DENY_IN_USE
        assert arm(stranger, 0.0, seen=seen)[0] == mavlink2.MAV_RESULT_DENIED
        for _ in range(20):
            stranger.send_raw(controls_frame(stranger, (1.0, 1.0), flags=0, nonce=NONCE))
        assert wait_until(lambda: server.stats.refused.get("actuators from another host") == 20)
        assert server.armed and np.all(server.command == 0)
        wait_until(lambda: seen.extend(m for m, _ in stranger.poll(0.01)) or any(
            m.get_type() == "STATUSTEXT" for m in seen), 5.0)
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        assert any("in use by another host" in t for t in texts), texts
        for c in (owner, stranger):
            c.close()


def test_the_refused_arm_raises_rig_busy_naming_the_uri() -> None:
    with serve_in_thread("paper", lockstep=True) as server:
        uri = f"udpout:127.0.0.1:{server.address[1]}"
        owner = client(server.address[1])
        assert arm(owner)[0] == mavlink2.MAV_RESULT_ACCEPTED
        rig = open_rig(uri, params="paper")
        rig.open()
        with pytest.raises(RigBusy, match=f"rig {uri} is in use by another host"):
            rig.arm()
        rig.close()
        owner.close()


def test_the_host_pins_its_rig_and_ignores_forged_state(sim_run) -> None:
    """A host listening (udpin) gets 400 forged HIL_STATE_QUATERNION packets from another
    socket during its run: they are counted and ignored, and the run equals sim:."""
    plant = load_params("paper")
    host = MavlinkRig("udpin:127.0.0.1:0", plant)
    host.conn = MavConnection(host.uri, system_id=255, component_id=190)
    port = host.conn.local_address[1]
    server = RigServer(f"udpout:127.0.0.1:{port}", "paper", lockstep=True)
    stop = threading.Event()
    st = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    st.start()
    forger = MavConnection(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1)
    forged = forger.pack([forger.mav.hil_state_quaternion_encode(
        k * 1000, (1.0, 0.0, 0.0, 0.0), 0, 5.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        for k in range(1, 5)])
    done = threading.Event()

    def spam() -> None:
        # a burst first (120 frames queued on the host's socket however fast the run
        # goes: a lockstep second takes 0.2 s on an idle machine), then more until it ends
        for _ in range(30):
            forger.send_raw(forged)
        while not done.wait(0.005):
            forger.send_raw(forged)

    try:
        from controllers import make_controller, make_reference
        from twin.hal import SafeRig
        from twin.run.loop import run_closed_loop

        ctl = make_controller("annibocc", plant.model(), plant.control_period,
                              rng=np.random.default_rng(0))
        sp = threading.Thread(target=spam, daemon=True)
        rig = SafeRig(host)
        rig.open = lambda: (host.open(), sp.start())[0]  # spam once the rig is pinned
        run = run_closed_loop(ctl, rig, make_reference("paper"), 1.0)
    finally:
        done.set()
        stop.set()
        st.join(5.0)
        server.close()
        forger.close()
    assert not run.stopped_early, run.stop_reason
    assert host.quality.foreign >= 100
    d = max_diff(sim_run, run)
    assert d["state"] == 0.0 and d["true_state"] == 0.0


def test_a_rig_side_stop_stops_the_host_with_the_cause() -> None:
    """The rig disarms on its own mid-run (its envelope, narrowed under it): the host stops
    with RigStopped naming the cause; "completed" is never reported."""
    with serve_in_thread("paper", lockstep=True) as server:
        uri = f"udpout:127.0.0.1:{server.address[1]}"

        def narrow() -> None:
            wait_until(lambda: server.twin.steps > 100)
            server.envelope = Envelope(pitch=(-1e-9, 1e-9))

        t = threading.Thread(target=narrow, daemon=True)
        t.start()
        run = paper_run(uri, 2.0)
        t.join(5.0)
    assert run.stopped_early and isinstance(run.error, RigStopped)
    assert run.error.cause == "envelope"
    assert "disarmed" in run.stop_reason and uri in run.stop_reason
    assert 100 < run.steps < 2000


def test_a_udpout_host_socket_only_hears_its_rig() -> None:
    """udpout is a connected socket: datagrams from others never reach the host."""
    with serve_in_thread("paper", lockstep=True) as server:
        c = client(server.address[1])
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        hb = c.pack([c.mav.heartbeat_encode(4, 0, 0, 0, 3, 3)])
        other.sendto(hb, c.local_address)
        assert c.poll(0.2) == []
        other.close()
        c.close()
