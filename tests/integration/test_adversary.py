"""The spoofer and the jammer as real OS processes beside the UGV simulator, over loopback Zenoh.

A test client plays the operator (arm, offboard, setpoints, a plan record on the picture)
and watches what the operator sees (``swarm/ugv/<id>/state``), what physics does
(``sim/truth/<id>``) and what the adversary reports (``sim/adversary/<name>``).
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from conftest import sim_vehicles_command

from groundstation.protocol import keys
from groundstation.protocol.payload import decode, encode
from groundstation.protocol.picture import PlanRecord
from groundstation.protocol.sim import AdversaryReport, Truth
from groundstation.protocol.swarm import Command, Setpoint, VehicleState

pytestmark = pytest.mark.integration

SPEEDUP = "5"
SLOT_S = 2.0
#: Wall seconds a fresh adversary process may take to come up on a loaded machine.
LAUNCH_WALL_S = 4.0
# Two clusters joined by the single link ugv3-ugv4 (1.1 m; rho2 = 1.5 m): the worst link to
# jam is that bridge, and ugv3 (two full links and the bridge) has the largest degree.
MISSION_TEXT = f"""
name = "adversary-test"
origin = {{ lat_deg = 47.397742, lon_deg = 8.545594, alt_m = 488.0 }}
[links.same_team]
rho1_m = 1.0
rho2_m = 1.5
alpha = 5.0
[links.cross_team]
rho1_m = 1.0
rho2_m = 1.5
alpha = 5.0
[game]
updates = 50
max_step_m = 0.5
slot_s = {SLOT_S}
tolerance = 1e-3
[[teams]]
name = "ugv"
transport = "zenoh"
period = 1
offset = 0
min_separation_m = 0.5
altitude_m = [0.0, 0.0]
positions = [[0.0, 0.0, 0.0], [0.0, 0.8, 0.0], [0.7, 0.4, 0.0], [1.8, 0.4, 0.0], [2.5, 0.4, 0.0]]
"""
IDS = ("ugv1", "ugv2", "ugv3", "ugv4", "ugv5")
START = {v: np.array(p) for v, p in zip(IDS, [[0.0, 0.0, 0.0], [0.0, 0.8, 0.0], [0.7, 0.4, 0.0],
                                               [1.8, 0.4, 0.0], [2.5, 0.4, 0.0]], strict=True)}


class Latest:
    """Latest payload per name on a key expression, with a history, as a client sees them."""

    def __init__(self, session, key: str, cls, name) -> None:
        self.latest: dict[str, object] = {}
        self.history: list[object] = []
        self._cls, self._name = cls, name
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        msg = decode(self._cls, sample.payload.to_bytes())
        with self._cond:
            self.latest[self._name(msg)] = msg
            self.history.append(msg)
            self._cond.notify_all()

    def wait(self, predicate, what: str, timeout_s: float = 15.0):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                try:
                    if predicate(self.latest):
                        return self.latest
                except KeyError:
                    pass
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out waiting for {what}; latest: {self.latest}")
                self._cond.wait(left)


@pytest.fixture
def field(tmp_path, start_sim, zenoh_client):
    """The UGV simulator on the test mission, a client and its three views of the field."""
    mission = tmp_path / "adversary.toml"
    mission.write_text(MISSION_TEXT)
    t0 = f"{time.time() + 0.5:.3f}"  # one mission clock for every process, as in a drill
    sim = start_sim("ugv", mission, "--speedup", SPEEDUP, "--setpoint-timeout", "1000",
                    "--t0-wall", t0)
    client = zenoh_client(sim.locators)
    states = Latest(client, keys.team_channel("ugv", keys.STATE), VehicleState,
                    lambda s: s.vehicle_id)
    truth = Latest(client, keys.sim_channel(keys.TRUTH), Truth, lambda t: t.vehicle_id)
    reports = Latest(client, keys.sim_channel(keys.ADVERSARY), AdversaryReport,
                     lambda r: r.source)
    states.wait(lambda s: set(s) == set(IDS), "every UGV's state")
    return dict(mission=mission, sim=sim, client=client, states=states, truth=truth,
                reports=reports, start=start_sim, t0=t0)


def pos(msg) -> np.ndarray:
    return np.array(msg.position_enu_m)


def fly(f, vid: str, target: np.ndarray) -> None:
    """Put ``vid`` in offboard towards ``target``, then arm it (the operator's C2).

    Setpoints and commands are separate subscriptions, so the setpoint is repeated until
    the offboard switch (which needs a fresh one) is seen to have happened.
    """
    client = f["client"]
    deadline = time.monotonic() + 15.0
    while f["states"].latest[vid].mode != "offboard":
        assert time.monotonic() < deadline, f"{vid} never switched to offboard"
        client.put(keys.setpoint_key("ugv", vid), encode(Setpoint(tuple(map(float, target)), 0.0)))
        client.put(keys.cmd_key("ugv", vid), encode(Command("offboard", 0.0)))
        time.sleep(0.1)
    client.put(keys.cmd_key("ugv", vid), encode(Command("arm", 0.0)))
    f["states"].wait(lambda s: s[vid].armed, f"{vid} armed")


def attacker(f, kind: str, *flags: str, shared_t0: bool = True):
    """Start an adversary on the simulator's clock: the drill's ``--t0-wall``, or (not
    ``shared_t0``) none, so that it adopts the mission time of the truth it hears."""
    t0 = ("--t0-wall", f["t0"]) if shared_t0 else ()
    return f["start"](kind, f["mission"], "--speedup", SPEEDUP, *t0,
                      "--zenoh-connect", *f["sim"].locators, *flags)


def test_hold_spoof_freezes_the_body_while_the_operator_sees_it_arrive_then_sigterm(field):
    f, victim = field, "ugv2"
    planned = START[victim] + np.array([1.2, 0.6, 0.0])
    spoofer = attacker(f, "spoofer", "--victim", victim, "--strategy", "hold")
    f["reports"].wait(lambda r: r["spoofer"].active, "the spoofer's active report")
    plan = PlanRecord("ugv", 1, 0.0, 0.0, 0.0, None, "optimal", "", 0.0, 0.0, 0.0,
                      {victim: tuple(planned)}, (), ())
    f["client"].put(keys.plan_key("ugv"), encode(plan))  # the picture: where it was told to go
    f["reports"].wait(lambda r: np.allclose(r["spoofer"].claimed_enu_m[victim], planned),
                      "the counterfeit claiming the planned point")
    # a later plan that leaves the victim out (its planner froze it) tells it nothing new
    later = PlanRecord("ugv", 2, 2.0, 0.0, 0.0, None, "optimal", "", 0.0, 0.0, 0.0,
                       {"ugv1": tuple(START["ugv1"])}, (), ())
    f["client"].put(keys.plan_key("ugv"), encode(later))
    fly(f, victim, planned)
    f["states"].wait(lambda s: np.linalg.norm(pos(s[victim]) - planned) < 0.1,
                     "the reported position at the planned point")
    t_seen = f["truth"].latest[victim].t_s
    f["truth"].wait(lambda t: t[victim].t_s > t_seen + 3.0, "3 s of mission time")
    track = [(t.t_s, pos(t)) for t in f["truth"].history if t.vehicle_id == victim]
    drift = max(np.linalg.norm(p - START[victim]) for _, p in track)
    assert drift < 0.3, track[::10]  # the body stayed put: the paper's frozen robot
    report = f["reports"].wait(lambda r: "spoofer" in r, "the spoofer's report")["spoofer"]
    assert report.action == "spoof" and report.targets == (victim,) and report.strategy == "hold"
    assert np.allclose(report.claimed_enu_m[victim], planned)
    assert report.since_t_s is not None and report.since_t_s < report.t_s

    spoofer.proc.send_signal(signal.SIGTERM)
    assert spoofer.proc.wait(10) == 0
    final = f["reports"].wait(lambda r: not r["spoofer"].active, "the final report")["spoofer"]
    assert final.until_t_s is not None and final.since_t_s < final.until_t_s <= final.t_s
    # back on the sky signal: the report is the truth again, and the robot now drives there
    f["truth"].wait(lambda t: np.linalg.norm(pos(t[victim]) - planned) < 0.2,
                    "the released robot reaching the planned point", timeout_s=20.0)


def test_drag_spoof_drags_the_body_and_a_killed_spoofer_lapses(field):
    f, victim = field, "ugv5"
    fly(f, victim, START[victim])  # told to stay where it is
    spoofer = attacker(f, "spoofer", "--victim", victim, "--strategy", "drag",
                       "--drag-m-s", "0.5")
    f["truth"].wait(lambda t: np.linalg.norm(pos(t[victim]) - START[victim]) > 1.0,
                    "the body dragged 1 m")
    state, truth = f["states"].latest[victim], f["truth"].latest[victim]
    lie = pos(state) - pos(truth)
    assert np.linalg.norm(lie) > 0.8  # the fix is off the truth ...
    assert np.dot(lie, pos(truth) - START[victim]) < 0  # ... and the body went the other way
    report = f["reports"].wait(lambda r: "spoofer" in r, "the spoofer's report")["spoofer"]
    assert report.active and report.strategy == "drag" and report.targets == (victim,)

    spoofer.proc.send_signal(signal.SIGKILL)  # no goodbye: the capture must lapse by itself
    spoofer.proc.wait(10)
    f["states"].wait(lambda s: np.linalg.norm(pos(s[victim]) - pos(f["truth"].latest[victim]))
                     < 0.2, "the receiver back on the sky")
    # and the controller, seeing the truth again, brings the body back
    f["truth"].wait(lambda t: np.linalg.norm(pos(t[victim]) - START[victim]) < 0.2,
                    "the robot back at its setpoint", timeout_s=20.0)


def heard(states, a: str, b: str) -> bool:
    return b in states[a].neighbours and a in states[b].neighbours


def test_link_jamming_of_the_worst_link_for_one_update(field):
    f = field
    assert all(heard(f["states"].latest, *link) for link in [("ugv3", "ugv4"), ("ugv1", "ugv2")])
    # one update that starts well after the jammer is up (a fresh process takes a second or
    # more on a loaded machine, five mission seconds at this speedup)
    now_s = (time.time() - float(f["t0"])) * float(SPEEDUP)
    k = int(now_s // SLOT_S) + 1 + int(np.ceil(LAUNCH_WALL_S * float(SPEEDUP) / SLOT_S))
    jammer = attacker(f, "jammer", "--mode", "link", "--target", "worst", "--start-update",
                      str(k), "--duration-updates", "1")
    f["states"].wait(lambda s: not heard(s, "ugv3", "ugv4") and "ugv4" not in s["ugv3"].neighbours,
                     "the bridge unheard at both ends", timeout_s=30.0)
    assert heard(f["states"].latest, "ugv1", "ugv2")  # other links untouched
    report = f["reports"].wait(lambda r: "jammer" in r and r["jammer"].active,
                               "the jammer's report")["jammer"]
    assert report.action == "jam_link" and report.targets == ("ugv3", "ugv4") and report.active
    assert report.since_t_s >= (k - 1) * SLOT_S and report.until_t_s == k * SLOT_S  # update k
    assert jammer.proc.wait(30) == 0  # the window ended: the jammer leaves by itself
    f["states"].wait(lambda s: heard(s, "ugv3", "ugv4"), "the bridge heard again")
    final = f["reports"].wait(lambda r: not r["jammer"].active, "the jammer's last report")["jammer"]
    assert not final.active and final.until_t_s >= k * SLOT_S


def test_node_flooding_silences_the_victim_both_ways_until_sigint_on_the_adopted_clock(field):
    f = field
    # the simulator's clock 2.5 s or more ahead of a fresh process's own, so that a jammer
    # that did not adopt it would be told apart
    f["states"].wait(lambda s: s["ugv1"].t_s >= 2.5, "the simulator's mission time 2.5 s")
    jammer = attacker(f, "jammer", "--mode", "node", "--target", "ugv3", shared_t0=False)
    f["states"].wait(lambda s: not s["ugv3"].neighbours
                     and all("ugv3" not in s[v].neighbours for v in IDS),
                     "ugv3 hearing no one and heard by no one")
    assert heard(f["states"].latest, "ugv4", "ugv5")
    report = f["reports"].wait(lambda r: "jammer" in r and r["jammer"].active,
                               "the jammer's report")["jammer"]
    assert report.action == "flood_node" and report.targets == ("ugv3",)
    assert report.until_t_s is None
    jammer.proc.send_signal(signal.SIGINT)
    assert jammer.proc.wait(10) == 0
    f["states"].wait(lambda s: heard(s, "ugv3", "ugv1") and heard(s, "ugv3", "ugv4"),
                     "ugv3 back on the air")
    f["reports"].wait(lambda r: not r["jammer"].active, "the jammer's last report")


def test_heard_qualities_carry_the_mission_noise(field):
    f = field
    samples = []
    last = None
    while len(samples) < 40:  # 40 reports of ugv1, each a fresh measurement
        s = f["states"].wait(lambda s, last=last: s["ugv1"] is not last, "a fresh ugv1 state")
        last = s["ugv1"]
        samples.append(last.neighbours["ugv2"])  # 0.8 m: the true quality is 1
    q = np.array(samples)
    assert q.max() <= 1.0 and q.min() < 0.995 and q.min() > 0.9  # 0.02 noise, clipped at 1


@pytest.mark.parametrize("argv, needle", [
    (["spoofer", "MISSION", "--victim", "uav9"], "--victim: no vehicle 'uav9'"),
    (["spoofer", "MISSION", "--strategy", "zigzag"], "--strategy"),
    (["jammer", "MISSION", "--mode", "link", "--target", "ugv1"], "--target must be worst or ID-ID"),
    (["jammer", "MISSION", "--mode", "node", "--target", "ugv1", "--c2-too"], "--c2-too"),
    (["jammer", "MISSION", "--start-update", "0"], "--start-update must be an integer >= 1"),
])
def test_bad_flags_are_one_line_and_exit_2(tmp_path, argv, needle):
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION_TEXT)
    argv = [str(mission) if a == "MISSION" else a for a in argv]
    out = subprocess.run([*sim_vehicles_command(), *argv], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 2
    assert needle in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("kind", ["spoofer", "jammer"])
def test_help(kind):
    out = subprocess.run([*sim_vehicles_command(), kind, "--help"], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0 and "--start-update" in out.stdout and "docs/adversary.md" in out.stdout
