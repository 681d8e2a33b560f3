"""A real ``sim-vehicles ugv`` process fed forged payloads over a real Zenoh session: setpoints
that are NaN or 1e200 away, beacons that speak for a vehicle their key does not name (or for
one the simulator hosts). It refuses each, counts and logs why, its robot holds, and it keeps
running: honest setpoints and beacons that follow are obeyed and heard."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from test_ugv_sim import States, all_seen, until_offboard

from groundstation.mission import load_mission
from groundstation.model.links import weight, weight_matrix
from groundstation.protocol import keys
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import Beacon
from groundstation.protocol.swarm import Command, Setpoint

pytestmark = pytest.mark.integration

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
MISSION = load_mission(CASE_STUDY)
UGV = MISSION.team("ugv")
X = np.array(UGV.positions_enu_m)
UAV1 = tuple(float(c) for c in MISSION.team("uav").positions_enu_m[0])


def test_forged_setpoints_and_beacons_are_refused_and_the_sim_goes_on(start_sim, zenoh_client,
                                                                      tmp_path):
    exact = tmp_path / "exact_radio.toml"  # the model's qualities without measurement noise
    exact.write_text(CASE_STUDY.read_text() + "\n[radio]\nquality_noise = 0.0\n")
    sim = start_sim("ugv", exact, "--speedup", "5")
    client = zenoh_client(sim.locators)
    states = States(client).wait(all_seen, what="all UGV states")
    w = weight_matrix(X, np.zeros(len(X), dtype=int), MISSION.links)
    assert w[0, 1] > 0 and w[0, 1] < 1.0  # ugv1 hears ugv2, not as if they stood together
    sp, cmd = keys.setpoint_key("ugv", "ugv1"), keys.cmd_key("ugv", "ugv1")
    nan_setpoint = b'{"v":1,"kind":"setpoint","position_enu_m":[NaN,0,0],"t_s":0}'
    far_setpoint = encode(Setpoint((1e200, 0.0, 0.0), 0.0))
    forged = [
        (cmd, encode(Command("arm", 0.0))),  # honest: the robot is armed, waiting for setpoints
        (sp, nan_setpoint), (sp, far_setpoint), (cmd, encode(Command("offboard", 0.0))),
        (sp, far_setpoint), (cmd, encode(Command("offboard", 0.0))),
        # the key names uav1, the body ugv3 (a vehicle this simulator hosts)
        (keys.beacon_key("uav1"), encode(Beacon("ugv3", "ugv", 0.0, tuple(X[2])))),
        (keys.beacon_key("uav1"), encode(Beacon("uav1", "uav", 0.0, (1e200, 0.0, 3.0)))),
        # someone else speaking for hosted ugv2, from where ugv1 stands (quality 1 if believed)
        (keys.beacon_key("ugv2"), encode(Beacon("ugv2", "ugv", 0.0, tuple(X[0])))),
    ]
    refused = 6  # 3 setpoints, 3 beacons
    for key, data in forged:
        client.put(key, data)
    states.wait(lambda s: s.latest["ugv1"].dropped == refused, what=f"{refused} refusals counted")
    seen = states.count
    states.wait(lambda s: s.count >= seen + 2 * len(UGV.vehicle_ids), what="states keep flowing")
    ugv1 = states.latest["ugv1"]
    assert sim.proc.poll() is None
    assert ugv1.armed and ugv1.mode == "hold"  # offboard refused: no setpoint it believes
    assert np.linalg.norm(np.array(ugv1.position_enu_m) - X[0]) < 0.15
    assert "uav1" not in ugv1.neighbours
    # heard from where ugv2 truly stands (armed, ugv1 may have crept a centimetre), not at 0 m
    assert ugv1.neighbours["ugv2"] == pytest.approx(w[0, 1], abs=0.005)
    assert float(weight(0.0, MISSION.links.same_team)) > w[0, 1] + 0.1

    # honest setpoints and a honest uav1 beacon afterwards: obeyed and heard
    toward = np.array([UAV1[0], UAV1[1], 0.0]) - X[0]
    target = X[0] + 1.5 * toward / np.linalg.norm(toward)  # closer to uav1: heard better
    assert float(weight(np.linalg.norm(target - np.array(UAV1)), MISSION.links.cross_team)) > 0.05
    stop = threading.Event()

    def stream() -> None:
        while not stop.is_set():
            client.put(sp, encode(Setpoint(tuple(target), 0.0)))
            client.put(keys.beacon_key("uav1"), encode(Beacon("uav1", "uav", 0.0, UAV1)))
            stop.wait(0.02)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        until_offboard(client, cmd, states)
        states.wait(lambda s: np.linalg.norm(np.array(s.latest["ugv1"].position_enu_m)
                                             - target) < 0.1, timeout_s=30.0, what="arrival")
        states.wait(lambda s: "uav1" in s.latest["ugv1"].neighbours, what="uav1 heard")
        heard = states.latest["ugv1"].neighbours["uav1"]
        at = np.array(states.latest["ugv1"].position_enu_m)  # RTK fix: within centimetres
        expect = float(weight(np.linalg.norm(at - np.array(UAV1)), MISSION.links.cross_team))
        assert heard == pytest.approx(expect, abs=0.01)
    finally:
        stop.set()
        streamer.join()
    assert states.latest["ugv1"].dropped == refused  # nothing honest was refused
    assert sim.terminate() == 0
    summary = sim.proc.stdout.read().decode()
    for reason in ("setpoint malformed", "setpoint.position_enu_m outside the mission box",
                   "beacon.vehicle_id disagrees with the key",
                   "beacon.position_enu_m outside the mission box",
                   "beacon.vehicle_id hosted here"):
        assert reason in summary, summary
    assert "refused 2: setpoint.position_enu_m outside the mission box" in summary
    log = sim.stderr()
    assert "WARNING" in log and "refused a payload on " + sp in log, log[-2000:]
