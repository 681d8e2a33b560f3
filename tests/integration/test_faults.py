"""Faults under load: a flood of malformed datagrams and Zenoh garbage
during a drill; junk at a UAV's planner port; host clocks 200 ms apart.

Every process is started in its own process group and stopped by the test (the drill
fixture of test_drill.py, the ``started`` fixture of test_by_hand.py, :class:`Flooder`).
"""

from __future__ import annotations

import secrets
import time

import pytest
from fault_helpers import (
    Flooder,
    planner_rx_counters,
    uav_sim_counters,
    udp_sockets_of,
    ugv_planner_drops,
    ugv_sim_counters,
)
from proc_helpers import wait_until
from test_by_hand import LEAD_S, by_hand_commands, plans, started  # noqa: F401 (a fixture)
from test_by_hand import UPDATES as BY_HAND_UPDATES
from test_drill import descendants_alive, drill  # noqa: F401 (drill: a fixture)

from groundstation.drill.supervise import free_tcp_port, free_udp_ports

#: A drill is five or more processes on 2 cores: the tests that run one (marked, not the
#: module) share one xdist worker, one drill at a time.
pytestmark = pytest.mark.integration

FLOOD_HZ = 10_000.0  # malformed datagrams per second at each of UAV 1's two sockets
ZENOH_FLOOD_HZ = 500.0  # garbage payloads per second on swarm/ugv/** (2,000: see the report)
#: with test_drill's --no-team-optimal
SHORT = ("--speedup", "5", "--attack", "none")
UPDATES = 8
SKEW_S = 0.2  # wall seconds between the two sides' mission time 0


def _argv_value(argv: list[str], flag: str) -> str:
    return argv[argv.index(flag) + 1]


def _wait_sockets(pid: int, n: int, timeout_s: float = 30.0) -> list[tuple[int, int]]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        socks = udp_sockets_of(pid)
        if len(socks) >= n:
            return socks
        time.sleep(0.1)
    raise AssertionError(f"process {pid} never opened {n} UDP sockets: {udp_sockets_of(pid)}")


@pytest.mark.xdist_group("drills")
def test_flood_of_garbage_is_counted_and_crashes_nothing(drill):  # noqa: F811
    # --insecure: the flooder's Zenoh session carries no certificate; with security on (the
    # default) it never links and nothing of it reaches swarm/** (test_zenoh_security.py).
    # Here the garbage must reach the parsers. How far the flooded game gets against an
    # undisturbed one is measured by benchmarks/flood.py, not asserted: on this shared
    # 2-core host the difference is the host's load as much as the flood's.
    d = drill(UPDATES, *SHORT, "--insecure", name="flooded")
    children = d.children()
    d.wait_for_update(1)  # both planners are up: the flood hits the game, not their start-up
    sim_argv = children["uav-sim"]["argv"]
    base = int(_argv_value(sim_argv, "--gcs").rsplit(":", 1)[1])  # UAV 1 -> planner port
    hub = _argv_value(sim_argv, "--zenoh-connect")
    # the simulator's sockets, one per UAV in mission order: UAV 1's is the oldest
    sim_port = _wait_sockets(children["uav-sim"]["pid"], 6)[0][0]
    flood = Flooder(d.out.parent / "flood.json", [f"127.0.0.1:{base}", f"127.0.0.1:{sim_port}"],
                    2 * FLOOD_HZ, zenoh=hub, zenoh_rate=ZENOH_FLOOD_HZ)
    try:
        while d.proc.poll() is None:
            assert flood.alive(), flood.log.read_text()
            time.sleep(0.2)
        code, out = d.wait()
    finally:
        stats = flood.stop()
    assert descendants_alive(d.out) == []
    doc = d.results()
    logs = {n: (d.out / "logs" / f"{n}.log").read_text()
            for n in ("uav-sim", "uav-planner", "ugv-sim", "ugv-planner")}

    # nothing crashed or was restarted, every update was played
    assert doc["failures"] == [], doc["failures"]
    assert all(p["exits"] == [] and p["restarts"] == 0 for p in doc["processes"]), doc["processes"]
    assert [u["k"] for u in doc["updates"]] == list(range(1, UPDATES + 1))
    assert doc["verdict"] in ("ok", "degraded"), doc["verdict_reasons"]
    assert code == (0 if doc["verdict"] == "ok" else 1), out

    # the flood arrived and was counted where it arrived
    sent = stats["udp_sent"]
    at_planner, at_sim = sent[f"127.0.0.1:{base}"], sent[f"127.0.0.1:{sim_port}"]
    assert at_planner > 0 and at_sim > 0, stats
    rx = planner_rx_counters(logs["uav-planner"])
    assert set(rx) == {"uav1"}, logs["uav-planner"][-3000:]
    assert rx["uav1"]["malformed"] + rx["uav1"]["unknown"] > 0 and rx["uav1"]["accepted"] > 0, rx
    sim = uav_sim_counters(logs["uav-sim"])
    assert sorted(sim) == [f"uav{k}" for k in range(1, 7)], logs["uav-sim"][-3000:]
    assert sim["uav1"]["malformed"] + sim["uav1"]["unknown"] > 0, sim["uav1"]
    for k in range(2, 7):  # the other UAVs saw nothing of it
        assert sim[f"uav{k}"]["malformed"] == sim[f"uav{k}"]["unknown"] == 0, sim
    ugv = ugv_sim_counters(logs["ugv-sim"])
    assert ugv["dropped_setpoint"] > 0 and ugv["dropped_cmd"] > 0 and ugv["ignored"] > 0, ugv
    planner_dropped, planner_ignored = ugv_planner_drops(logs["ugv-planner"])
    assert planner_dropped > 0 and planner_ignored > 0, logs["ugv-planner"][-3000:]
    print(f"\nflood: {stats['udp_rate_hz']:.0f} datagrams/s for {stats['wall_s']:.1f} s, zenoh "
          f"{stats['zenoh_rate_hz']:.0f}/s; counted: planner uav1 {rx['uav1']}, sim uav1 "
          f"{sim['uav1']}; ugv-sim {ugv}; final lambda2 {doc['final_lambda2']:.4f}; "
          f"verdict {doc['verdict']}: {doc['verdict_reasons']}")


def test_junk_at_a_uav_port_does_not_take_its_replies_away():
    """Before: the planner replied to the sender of the last datagram, so a flood at UAV 1's
    port took every setpoint and command (a drill ended at lambda_2 0.17 instead of 1.27)."""
    import socket

    from pymavlink.dialects.v20 import common as mav

    from groundstation.drill.supervise import free_udp_ports
    from groundstation.transport.c2 import C2Spec, GeoOrigin
    from groundstation.transport.mavlink_team import MavlinkTeamLink

    key = bytes(range(32))
    base = free_udp_ports(1)
    spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1",),
                  mission_vehicle_ids=("uav1",), origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=f"udpin://127.0.0.1:{base}", signing_key=key)
    vehicle, junk = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (vehicle, junk):
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
    signer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = key, True
    signer.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    link = MavlinkTeamLink(spec)
    link.start()
    try:
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 4, 3)
        vehicle.sendto(bytes(hb.pack(signer)), ("127.0.0.1", base))

        def from_the_link() -> bytes | None:
            try:
                return vehicle.recv(65535)
            except TimeoutError:
                return None

        # the link took uav1's address from its signed heartbeat: its GCS heartbeat comes
        wait_until(from_the_link, "the link's first datagram to uav1")
        for _ in range(50):  # junk, empty datagrams, then an unsigned heartbeat of system 1
            junk.sendto(b"\xfd\x09garbage", ("127.0.0.1", base))
            junk.sendto(b"", ("127.0.0.1", base))
            time.sleep(0.002)  # not faster than the link reads: the kernel would drop some
        junk.sendto(bytes(hb.pack(mav.MAVLink(None, srcSystem=1, srcComponent=1))),
                    ("127.0.0.1", base))
        # every datagram read (the unsigned heartbeat, sent last, is the second accepted)
        wait_until(lambda: any(" accepted=2 malformed=50 " in line and "empty=50 " in line
                               for line in link.rx_summary()), "the link to read the junk")
        link.send_setpoint("uav1", (1.0, 2.0, 3.0))
        got = []
        deadline = time.monotonic() + 3
        while not any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in got):
            assert time.monotonic() < deadline, got
            got += mav.MAVLink(None).parse_buffer(vehicle.recv(65535)) or []
        junk.settimeout(0.2)
        with pytest.raises(TimeoutError):
            junk.recv(65535)  # nothing of ours went to the flooder
        summary = link.rx_summary()
    finally:
        link.close()
        vehicle.close()
        junk.close()
    assert len(summary) == 1, summary  # every datagram counted, none taken for the vehicle's
    assert " accepted=2 malformed=50 " in summary[0] and "empty=50 peer_moves=1" in summary[0], \
        summary


@pytest.mark.drill
@pytest.mark.xdist_group("drills")
def test_host_clocks_200_ms_apart_still_play_every_slot(started, tmp_path):  # noqa: F811
    """The UGV side's processes are told a mission time 0 200 ms later than the UAV side's,
    as if their hosts' clocks disagreed by 200 ms (1 mission s at speedup 5, half a slot):
    every update still gets its team's plan."""
    key = tmp_path / "uav.key"
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    out = tmp_path / "runs"
    port, base = free_tcp_port(), free_udp_ports(6)
    t0 = time.time() + LEAD_S
    cmds = {side: by_hand_commands(key, out, port, base, repr(t0 + skew))
            for side, skew in (("uav", 0.0), ("ugv", SKEW_S))}
    started.start("uav-sim", cmds["uav"]["uav-sim"])
    started.wait_line("uav-sim", f"zenoh listening on tcp/127.0.0.1:{port}")
    for name in ("ugv-sim", "uav-planner", "ugv-planner"):
        started.start(name, cmds[name.split("-")[0]][name])
    for name in ("uav-planner", "ugv-planner"):
        assert started.procs[name].wait(LEAD_S + BY_HAND_UPDATES * 2.0 / 5.0 + 30) == 0, \
            started.all_logs()
        assert "joining the game" not in started.log(name), started.all_logs()
    uav = [p["k"] for p in plans(out / "uav" / "plan_uav.jsonl")]
    ugv = [p["k"] for p in plans(out / "ugv" / "plan_ugv.jsonl")]
    assert uav == list(range(1, BY_HAND_UPDATES + 1, 2)), started.all_logs()
    assert ugv == list(range(2, BY_HAND_UPDATES + 1, 2)), started.all_logs()
    # each plan was made from a fresh picture of the other team, despite the skew
    assert all(p["stale"] == [] for p in plans(out / "ugv" / "plan_ugv.jsonl")), ugv
    assert all(p["stale"] == [] for p in plans(out / "uav" / "plan_uav.jsonl")[1:]), uav
