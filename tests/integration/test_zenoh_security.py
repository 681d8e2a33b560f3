"""Zenoh security with real sessions and processes on loopback.

A UGV simulator started with ``--security DIR`` is driven by sessions of different
credentials; an authenticated ``drill``-role session watches its state. Then two short
secured drills: one calm, one whose jammer (role adversary) still floods through sim/**.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from drill_helpers import sequence_row
from mcap.reader import make_reader
from proc_helpers import wait_until
from test_ugv_sim import CASE_STUDY, UGV, States

from groundstation.mission import load_mission
from groundstation.protocol.payload import decode, encode
from groundstation.protocol.picture import PictureTrack
from groundstation.protocol.sim import Jam
from groundstation.protocol.swarm import Command, Setpoint, VehicleState
from groundstation.security import Scope, init_security_dir, zenoh_config_for
from groundstation.transport.zenoh_link import open_session

pytestmark = [pytest.mark.integration, pytest.mark.drill]  # simulators and drills

START = np.array(UGV.positions_enu_m[0])
TARGET = START + np.array([2.0, 0.5, 0.0])
#: Wall seconds a refused command stream runs: 15 mission seconds at speedup 5, time for
#: ugv1 to cross the 2 m to its target several times over had a single setpoint landed.
EXPOSURE_S = 3.0
#: How far a holding ugv1's reported fix may lie from its start: the fix carries the
#: team's GNSS noise (2 cm per horizontal axis), 8 sigma of its 2-D norm (P ~ 1e-14); a
#: robot that obeyed one setpoint would be on its way across the 2 m.
HOLD_M = 8 * UGV.gnss_noise_m
#: The case study's teams and vehicles, which narrow every session's access control.
SCOPE = Scope.of(load_mission(CASE_STUDY).teams)


@pytest.fixture(scope="module")
def sec(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("zsec") / "keys"
    init_security_dir(d)
    return d


@pytest.fixture
def sessions():
    """Factory of sessions (role None: no certificate); all closed on teardown."""
    opened = []

    def open_(locators, role=None, security=None, listen=None):
        s = open_session(listen, locators, security=security if role is None
                         else zenoh_config_for(role, sec_dir / role, SCOPE))
        opened.append(s)
        return s

    sec_dir = None

    def factory(sec_path):
        nonlocal sec_dir
        sec_dir = sec_path
        return open_

    yield factory
    for s in opened:
        s.close()


def command_stream(session, stop: threading.Event) -> threading.Thread:
    """arm, offboard and a setpoint to TARGET every 20 ms on ugv1, until ``stop``."""
    def run() -> None:
        session.put("swarm/ugv/ugv1/cmd", encode(Command("arm", 0.0)))
        n = 0
        while not stop.is_set():
            session.put("swarm/ugv/ugv1/setpoint", encode(Setpoint(tuple(TARGET), 0.0)))
            if n % 10 == 5:
                session.put("swarm/ugv/ugv1/cmd", encode(Command("offboard", 0.0)))
            n += 1
            stop.wait(0.02)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def assert_holds(states: States) -> None:
    """ugv1 kept receiving state updates, never armed or moved from its start."""
    seen = states.count
    states.wait(lambda s: s.count > seen + 30, what="fresh states")
    last: VehicleState = states.latest["ugv1"]
    assert not last.armed and last.mode != "offboard", last
    assert np.linalg.norm(np.array(last.position_enu_m) - START) < HOLD_M, last.position_enu_m


def intruders_command_while_the_planner_speaks(intruders, planner, states: States) -> None:
    """Each of ``intruders`` streams commands to ugv1 while ``planner`` puts its picture for
    EXPOSURE_S; then ugv1 must have held (:func:`assert_holds`)."""
    stop = threading.Event()
    streams = [command_stream(s, stop) for s in intruders]
    try:
        for k in range(int(EXPOSURE_S / 0.05)):
            planner.put("picture/ugv/plan", f"plan {k}".encode())
            time.sleep(0.05)
        assert_holds(states)
    finally:
        stop.set()
        for t in streams:
            t.join()


def started(start_sim, sec):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", "5", "--security", str(sec / "ugv-sim"))
    assert all(loc.startswith("tls/") for loc in sim.locators), sim.locators
    return sim


def test_a_session_without_credentials_cannot_connect_command_or_read(start_sim, sec, sessions):
    sim = started(start_sim, sec)
    open_ = sessions(sec)
    watcher = open_(sim.locators, "drill")
    states = States(watcher).wait(lambda s: "ugv1" in s.latest, what="ugv1 state")
    planner = open_(sim.locators, "ugv-planner")  # publishes the picture the intruders want
    plain = open_([loc.replace("tls/", "tcp/") for loc in sim.locators])  # plain TCP
    ca = str((sec / "drill" / "ca.pem").resolve())
    no_cert = open_(sim.locators, listen=["tcp/127.0.0.1:0"],  # TLS, CA known, no certificate
                    security={"transport/link/tls": {"root_ca_certificate": ca,
                                                     "verify_name_on_connect": False}})
    heard: list[str] = []
    keep = [s.declare_subscriber("picture/**", lambda x: heard.append(str(x.key_expr)))
            for s in (plain, no_cert)]
    intruders_command_while_the_planner_speaks((plain, no_cert), planner, states)
    assert heard == []
    assert list(plain.info.peers_zid()) == [] and list(no_cert.info.peers_zid()) == []
    assert len(list(watcher.info.peers_zid())) >= 2  # the sim and the planner: links work
    del keep
    assert sim.terminate() == 0


def test_an_adversary_reaches_sim_only(start_sim, sec, sessions):
    sim = started(start_sim, sec)
    open_ = sessions(sec)
    watcher = open_(sim.locators, "drill")
    states = States(watcher).wait(lambda s: all(v in s.latest for v in UGV.vehicle_ids),
                                  what="every UGV state")
    planner = open_(sim.locators, "ugv-planner")
    adversary = open_(sim.locators, "adversary")
    stolen: list[str] = []
    seen_by_drill: list[str] = []
    keep = [adversary.declare_subscriber("picture/**", lambda x: stolen.append(str(x.key_expr))),
            adversary.declare_subscriber("**", lambda x: stolen.append(str(x.key_expr))),
            watcher.declare_subscriber("picture/**", lambda x: seen_by_drill.append("x"))]
    # the gossip mesh forms: the adversary links to the planner directly, besides the sim
    wait_until(lambda: len(list(adversary.info.peers_zid())) >= 2, "the adversary's two links")
    # its physics works: flood ugv2's radio, the simulator obeys
    adversary.put("sim/jam/test", encode(Jam(links=(), nodes=("ugv2",))))
    states.wait(lambda s: not s.latest["ugv2"].neighbours
                and all("ugv2" not in s.latest[v].neighbours for v in UGV.vehicle_ids),
                what="ugv2 flooded by the adversary")
    intruders_command_while_the_planner_speaks((adversary,), planner, states)
    assert seen_by_drill, "the planner's picture reached nobody: the test would prove nothing"
    assert [k for k in stolen if k.startswith("picture/")] == []
    assert not [k for k in stolen if k.startswith("swarm/") and not k.endswith("setpoint")
                and not k.endswith("cmd")]  # its own puts come back locally, nothing else
    del keep
    assert sim.terminate() == 0


def test_the_ugv_planner_commands_the_robot(start_sim, sec, sessions):
    sim = started(start_sim, sec)
    open_ = sessions(sec)
    watcher = open_(sim.locators, "drill")
    states = States(watcher).wait(lambda s: "ugv1" in s.latest, what="ugv1 state")
    planner = open_(sim.locators, "ugv-planner")
    tokens = {str(r.ok.key_expr) for r in planner.liveliness().get("swarm/ugv/*", timeout=5.0)
              if r.ok is not None}
    assert tokens == {f"swarm/ugv/{v}" for v in UGV.vehicle_ids}
    stop = threading.Event()
    stream = command_stream(planner, stop)
    try:
        states.wait(lambda s: s.latest["ugv1"].armed and s.latest["ugv1"].mode == "offboard",
                    timeout_s=20.0, what="armed and offboard")
        states.wait(lambda s: np.linalg.norm(np.array(s.latest["ugv1"].position_enu_m)
                                             - TARGET) < 0.1, timeout_s=30.0, what="arrival")
    finally:
        stop.set()
        stream.join()
    assert sim.terminate() == 0


# --- secured drills end to end -----------------------------------------------------------
# Both read drills shared with other modules (conftest.py): the calm drill, secured as
# every drill is by default, and the drill under flooding.


@pytest.mark.xdist_group("drills")
def test_a_secured_drill_runs_over_tls_by_default(calm_drill):
    out, code, text = calm_drill.out, calm_drill.code, calm_drill.text
    assert code == 0, text
    assert "--insecure" not in text
    sec = out / "security"
    # one bundle per role; the drill's own folder never holds the CA key anywhere
    assert {p.name for p in sec.iterdir()} == {"uav-planner", "ugv-planner", "uav-sim",
                                               "ugv-sim", "adversary", "insider", "drill"}
    assert not [p for p in sec.rglob("*") if p.name == "ca.key"]
    assert oct(sec.stat().st_mode & 0o777) == "0o700"
    procs = json.loads((out / "processes.json").read_text())
    # in the case study the teams are named uav and ugv, so each child's name is its role
    assert {p["name"] for p in procs} == {"uav-sim", "uav-planner", "ugv-sim", "ugv-planner"}
    for p in procs:
        argv, role = p["argv"], p["name"]
        hub = argv[argv.index("--zenoh-connect") + 1]
        assert hub.startswith("tls/127.0.0.1:"), argv
        bundle = Path(argv[argv.index("--security") + 1])
        assert bundle == (sec / role).resolve(), argv  # its own bundle, not the folder
        private = {f.name for f in bundle.iterdir() if f.suffix == ".key"}
        assert private == {f"{role}.key", *({"uav.key"} if role.startswith("uav") else ())}
        if role.startswith("uav"):  # MAVLink signed with the team key of its own bundle
            assert Path(argv[argv.index("--signing-key") + 1]) == bundle / "uav.key"
        else:
            assert "--signing-key" not in argv
    assert not (out / "uav.key").exists()
    doc = json.loads((out / "results.json").read_text())
    assert doc["verdict"] == "ok", doc["verdict_reasons"]
    # the recorder (role drill) got every key space through the ACL: UGV C2, picture, physics
    with (out / "drill.mcap").open("rb") as f:
        topics = {c.topic.split("/")[0] for _, c, _ in make_reader(f).iter_messages()}
    assert {"swarm", "picture", "sim"} <= topics


@pytest.mark.xdist_group("drills")
def test_the_jammer_still_floods_through_sim_with_security_on(attack_sequence):
    run = attack_sequence
    out, doc = run.out, run.results()
    # the verdict judges the drill (missed plans, exits, restarts, stale pictures, lost
    # vehicles, problems reported), never the attacks it played: the flooding leaves it ok
    # (the sequence's last attack, a drag spoof, may part TRUE and BELIEVED by the end)
    assert all(r.startswith("TRUE and BELIEVED") for r in doc["verdict_reasons"]), run.text
    row = sequence_row(doc, "dos")
    procs = {p["name"]: p["argv"] for p in json.loads((out / "processes.json").read_text())}
    (jammer,) = [a for n, a in procs.items() if n.startswith("dos-jammer")]
    assert jammer[jammer.index("--zenoh-connect") + 1].startswith("tls/")
    bundle = Path(jammer[jammer.index("--security") + 1])
    assert bundle.name == "adversary"  # the adversary is handed its own bundle only
    assert {f.name for f in bundle.iterdir() if f.suffix == ".key"} == {"adversary.key"}
    assert "--insecure" not in jammer
    target = row["target"]
    team = target.rstrip("0123456789")
    jams, heard = [], []
    with (out / "drill.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.startswith("sim/jam/"):
                jams.append(channel.topic)
            elif channel.topic == f"picture/{team}/track/{target}":
                heard.append(decode(PictureTrack, message.data).neighbours)
    assert jams, "no jamming signal crossed to the drill"
    # the victim's own planner saw its radio silenced (its track, UAV or UGV alike), and
    # hearing its neighbours outside the attack
    assert any(n for n in heard) and {} in heard, (target, heard)
