"""The UGV simulator as a real OS process, driven and fuzzed over loopback Zenoh."""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.model.links import weight, weight_matrix
from groundstation.protocol.payload import decode, encode
from groundstation.protocol.sim import Beacon, GnssSpoof, Jam, Truth
from groundstation.protocol.swarm import Command, Setpoint, VehicleState

pytestmark = pytest.mark.integration

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
MISSION = load_mission(CASE_STUDY)
UGV = MISSION.team("ugv")
SPEEDUP = "5"


class States:
    """Latest VehicleState of each vehicle of a team, as a client sees them."""

    def __init__(self, session, team: str = "ugv") -> None:
        self.latest: dict[str, VehicleState] = {}
        self.count = 0
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(f"swarm/{team}/*/state", self._on)

    def _on(self, sample) -> None:
        s = decode(VehicleState, sample.payload.to_bytes())
        with self._cond:
            self.latest[s.vehicle_id] = s
            self.count += 1
            self._cond.notify_all()

    def wait(self, predicate, timeout_s: float = 10.0, what: str = "condition"):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    seen = {k: (v.position_enu_m, v.mode) for k, v in self.latest.items()}
                    raise AssertionError(f"timed out waiting for {what}; latest: {seen}")
                self._cond.wait(left)
            return self


def until_offboard(client, cmd_key: str, states: States, vehicle: str = "ugv1",
                   timeout_s: float = 30.0) -> None:
    """Ask for OFFBOARD on ``cmd_key`` after each fresh state until ``vehicle`` is in it (it
    is refused until a setpoint has arrived)."""
    deadline = time.monotonic() + timeout_s
    while states.latest[vehicle].mode != "offboard":
        assert time.monotonic() < deadline, states.latest[vehicle]
        client.put(cmd_key, encode(Command("offboard", 0.0)))
        seen = states.count
        states.wait(lambda s, seen=seen: s.count > seen, what="a fresh state")


def all_seen(states: States) -> bool:
    return all(v in states.latest for v in UGV.vehicle_ids)


def test_arm_offboard_setpoint_arrival_then_failsafe_hold(start_sim, zenoh_client):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", SPEEDUP)
    client = zenoh_client(sim.locators)
    states = States(client).wait(lambda s: "ugv1" in s.latest, what="ugv1 state")
    start = np.array(UGV.positions_enu_m[0])
    target = start + np.array([2.0, 0.5, 0.0])
    key = "swarm/ugv/ugv1"
    client.put(f"{key}/cmd", encode(Command("arm", 0.0)))
    stop = threading.Event()

    def stream() -> None:
        while not stop.is_set():
            client.put(f"{key}/setpoint", encode(Setpoint(tuple(target), 0.0)))
            stop.wait(0.02)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        # offboard is refused until a setpoint has arrived: asked again until it holds
        until_offboard(client, f"{key}/cmd", states)
        states.wait(lambda s: s.latest["ugv1"].mode == "offboard" and s.latest["ugv1"].armed,
                    what="armed and offboard")
        deadline = time.monotonic() + 30.0
        while np.linalg.norm(np.array(states.latest["ugv1"].position_enu_m) - target) >= 0.1:
            assert time.monotonic() < deadline, states.latest["ugv1"]
            # a stream stalled past the 1 mission s timeout on a loaded host trips the
            # failsafe: engaged again, as a planner does
            if states.latest["ugv1"].mode == "hold":
                until_offboard(client, f"{key}/cmd", states)
            seen = states.count
            states.wait(lambda s, seen=seen: s.count > seen, what="a fresh state")
        state = states.latest["ugv1"]
        assert state.position_enu_m[2] == 0.0
        assert state.fix_type == 6 and state.satellites > 0
        assert np.linalg.norm(state.velocity_enu_m_s) <= UGV.max_speed_m_s + 1e-9
    finally:
        stop.set()
        streamer.join()
    # setpoints stopped: after the 1 s (mission) timeout it holds where it is
    states.wait(lambda s: s.latest["ugv1"].mode == "hold", timeout_s=30.0, what="failsafe")
    seen = states.count  # and stays there over the next reports of every vehicle
    states.wait(lambda s: s.count >= seen + 5 * len(UGV.vehicle_ids), what="fresh states")
    assert states.latest["ugv1"].mode == "hold"
    assert np.linalg.norm(np.array(states.latest["ugv1"].position_enu_m) - target) < 0.15
    assert states.latest["ugv2"].mode == "hold" and not states.latest["ugv2"].armed
    assert sim.terminate() == 0


def test_neighbours_follow_radio_model_beacons_and_jamming(start_sim, zenoh_client, tmp_path):
    exact = tmp_path / "exact_radio.toml"  # the model's qualities without measurement noise
    exact.write_text(CASE_STUDY.read_text() + "\n[radio]\nquality_noise = 0.0\n")
    sim = start_sim("ugv", exact, "--speedup", SPEEDUP)
    client = zenoh_client(sim.locators)
    states = States(client).wait(all_seen, what="all UGV states")
    tokens = {str(r.ok.key_expr) for r in client.liveliness().get("swarm/ugv/*", timeout=2.0)
              if r.ok is not None}
    assert tokens == {f"swarm/ugv/{v}" for v in UGV.vehicle_ids}
    x = np.array(UGV.positions_enu_m)
    w = weight_matrix(x, np.zeros(len(x), dtype=int), MISSION.links)
    ids = UGV.vehicle_ids
    # once a full neighbour window of beacons is in, each hears the vehicles w links it to
    states.wait(lambda s: all(s.latest[v].neighbours.keys() == {
        ids[j] for j in range(len(ids)) if j != i and w[i, j] > 0} for i, v in enumerate(ids)),
        what="every UGV hearing its links")
    for i, v in enumerate(ids):
        expected = {ids[j]: w[i, j] for j in range(len(ids)) if j != i and w[i, j] > 0}
        got = states.latest[v].neighbours
        assert got.keys() == expected.keys(), v
        for k in expected:
            assert got[k] == pytest.approx(expected[k], rel=1e-9)

    # a remote UAV beacon is heard with the cross-team law at TRUE positions
    uav_pos = np.array(MISSION.team("uav").positions_enu_m[0])
    stop = threading.Event()

    def beacons() -> None:
        while not stop.is_set():
            client.put("sim/beacon/uav1", encode(Beacon("uav1", "uav", 0.0, tuple(uav_pos))))
            stop.wait(0.02)

    thread = threading.Thread(target=beacons, daemon=True)
    thread.start()
    try:
        q = float(weight(np.linalg.norm(x[0] - uav_pos), MISSION.links.cross_team))
        assert q > 0
        states.wait(lambda s: "uav1" in s.latest["ugv1"].neighbours, what="uav1 heard")
        assert states.latest["ugv1"].neighbours["uav1"] == pytest.approx(q, rel=1e-9)
        # jam the link ugv1-uav1 and flood ugv2
        client.put("sim/jam/test", encode(Jam(links=(("ugv1", "uav1"),), nodes=("ugv2",))))
        states.wait(lambda s: "uav1" not in s.latest["ugv1"].neighbours
                    and not s.latest["ugv2"].neighbours
                    and all("ugv2" not in s.latest[v].neighbours for v in ids),
                    what="jamming in force")
        assert "ugv3" in states.latest["ugv4"].neighbours  # untouched links still heard
        client.put("sim/jam/test", encode(Jam(links=(("ugv1", "uav1"),), nodes=("ugv2",),
                                              until_t_s=0.0)))
        states.wait(lambda s: "uav1" in s.latest["ugv1"].neighbours
                    and "ugv1" in s.latest["ugv2"].neighbours, what="jamming lifted")
    finally:
        stop.set()
        thread.join()


def test_fuzzed_payloads_are_dropped_and_counted(start_sim, zenoh_client):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", SPEEDUP)
    client = zenoh_client(sim.locators)
    states = States(client).wait(all_seen, what="all UGV states")
    rng = np.random.default_rng(7)
    valid = [encode(Setpoint((1.0, 2.0, 0.0), 0.0)), encode(Command("arm", 0.0)),
             encode(Beacon("uav1", "uav", 0.0, (0.0, 0.0, 3.0))), encode(Jam(nodes=("ugv1",)))]
    keys = ["swarm/ugv/ugv1/setpoint", "swarm/ugv/ugv2/cmd", "sim/beacon/uav9", "sim/jam/fuzz",
            "sim/gnss/ugv3"]
    sent = 0
    for i in range(300):
        if i % 3 == 0:
            data = rng.bytes(int(rng.integers(0, 60)))
        else:
            whole = valid[i % len(valid)]
            data = whole[:int(rng.integers(0, len(whole)))]  # truncated: never valid
        client.put(keys[i % len(keys)], data)
        sent += 1
    # a well-formed beacon on the wrong key, and a setpoint with NaN text
    client.put("sim/beacon/uav9", valid[2])
    client.put("swarm/ugv/ugv1/setpoint",
               b'{"v":1,"kind":"setpoint","position_enu_m":[NaN,0,0],"t_s":0}')
    sent += 2
    client.put("swarm/ugv/ugv99/setpoint", valid[0])  # unknown vehicle: ignored, not dropped
    before = states.count
    states.wait(lambda s: s.latest["ugv1"].dropped == sent, what=f"{sent} drops counted")
    states.wait(lambda s: s.count > before + 30, what="states keep flowing")
    assert sim.proc.poll() is None
    assert all(not s.armed for s in states.latest.values())  # nothing got through
    assert sim.terminate() == 0
    summary = sim.proc.stdout.read().decode()
    assert f"dropped {sent} malformed payloads" in summary
    assert "ignored 1 for unknown vehicles" in summary


def test_sigterm_and_sigint_exit_zero(start_sim):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", SPEEDUP)
    assert sim.terminate() == 0
    assert "sim-vehicles ugv: stopped at mission t = " in sim.proc.stdout.read().decode()
    sim = start_sim("ugv", CASE_STUDY, "--speedup", SPEEDUP)
    sim.proc.send_signal(2)
    assert sim.proc.wait(10) == 0


def test_counterfeit_gnss_moves_the_reported_position_only(start_sim, zenoh_client):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", SPEEDUP)
    client = zenoh_client(sim.locators)
    states = States(client).wait(all_seen, what="all UGV states")
    truth = {}
    sub = client.declare_subscriber(
        "sim/truth/ugv3", lambda smp: truth.update(t=decode(Truth, smp.payload.to_bytes())))
    claimed = (20.0, -5.0, 0.0)
    client.put("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "spoofer", -100.0, claimed)))
    states.wait(lambda s: np.linalg.norm(np.array(s.latest["ugv3"].position_enu_m)
                                         - claimed) < 0.1, what="captured fix")
    deadline = time.monotonic() + 5.0
    while "t" not in truth and time.monotonic() < deadline:
        time.sleep(0.02)
    assert truth["t"].position_enu_m == pytest.approx(UGV.positions_enu_m[2])
    # the radio does not care: neighbours still from TRUE positions
    assert "ugv2" in states.latest["ugv3"].neighbours
    client.put("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "spoofer", -100.0, claimed, 0.0)))
    states.wait(lambda s: np.linalg.norm(np.array(s.latest["ugv3"].position_enu_m)
                                         - UGV.positions_enu_m[2]) < 0.1, what="released")
    sub.undeclare()


def test_mission_error_is_one_line_exit_2(tmp_path, sim_command):
    bad = tmp_path / "bad.toml"
    bad.write_text(CASE_STUDY.read_text().replace("max_step_m", "max_stride_m"))
    done = subprocess.run([*sim_command, "ugv", str(bad)], capture_output=True,
                          text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1
    assert "game.max_stride_m: unknown key" in done.stderr and str(bad) in done.stderr
