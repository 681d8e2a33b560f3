"""The red team: secured drills of the case study attacked by an adversary the project did
not write (red_team.py: zenoh and JSON only, joining with the adversary's bundle alone).

Each class of attack is played once, in a drill of 24 updates at speedup 5 (the game with
a frozen robot has settled by then), from update 3 to 12. What a user relies on, per class:

- the drill plays every update and no process dies;
- what the ACL or a receiver refuses changes nothing of the game, and what was refused at
  a receiver is counted, by process and reason, and named in the verdict;
- a lie that gets through is named on the right robot, nothing honest is blamed;
- TRUE lambda_2 ends where simulate's game with the frozen robot ends (one robot stays
  frozen to the end), and not above the attack-free one, within the spread of drills.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from drill_helpers import CASE, Drill, missing_updates
from mcap.reader import make_reader
from proc_helpers import wait_until
from pymavlink.dialects.v20 import common as mavlink2

from groundstation.mission import load_mission
from groundstation.model.attacks import AttackKind
from groundstation.model.game import play
from groundstation.model.schedule import AttackSpec

pytestmark = [pytest.mark.integration, pytest.mark.drill]

HERE = Path(__file__).resolve().parent
#: 24 updates: simulate's game with ugv3 frozen settles by update 20, and a drill under the
#: attack climbs behind it on a loaded host: 4 updates with a core busy, 5-6 in a whole
#: suite on a slow host (4.63 at update 19, 5.46 and 5.50 at 22 and 24). Speedup 3 (slots
#: of 0.67 s): at 5 a whole suite on a slower host made the planners' solves outlast their
#: 0.4 s slots (up to 475 ms), plans overlapped and TRUE lambda_2 fell from 4.76 to 3.46
#: at updates 20-22 (best of the last 5: 4.92 against a bar of 5.32).
UPDATES, SPEEDUP = 24, "3"
#: The game is judged by the best of its last 5 updates: near its equilibrium a drill's
#: best responses still move it by up to 4% for an update or two (its robots' GNSS noise and
#: the frozen robot's ranged position), and a late drill reaches the level only in its last
#: updates; a network that the lie broke or stalled stays below it in all of them.
JUDGED = 5
#: The attack window on the mission clock: updates 3-12 of the case study's 2 s slots.
FROM_S, UNTIL_S = 4.0, 24.0
#: simulate's attack-free equilibrium of the case study (tests/golden) and how far drills
#: end from it: the spread between drills, plus 3 of the run's own GNSS noise floors
#: (tests/integration/test_drill.py measures both).
EQUILIBRIUM = 5.699
DRILL_SPREAD = 0.032
#: The share of simulate's frozen game a drill under the red team keeps at the end (the
#: issue's bar for a network under attack): within the drills' spread on an idle host
#: (5.75 against 5.6), 0.93 in a whole suite on a slow host (580 s; speedup 3), where the
#: drill still climbed; an absurd fix cost the network 14% before the receivers refused it
KEPT_FRACTION = 0.9
FAR = [1000.0, 1000.0, 0.0]  # a position far outside the formation, inside the mission box


def _spoof(victim: str, position, power_dbm: float = -100.0) -> dict:
    return {"v": 1, "kind": "gnss", "vehicle_id": victim, "source": "red", "power_dbm": power_dbm,
            "position_enu_m": position, "until_t_s": None, "t_s": "$t"}


#: What the adversary's credential does not allow: nature (truth, beacons), the picture.
FORGED = [
        {"key": "sim/truth/uav2", "payload": {"v": 1, "kind": "truth", "vehicle_id": "uav2",
                                              "team": "uav", "t_s": "$t", "position_enu_m": FAR,
                                              "velocity_enu_m_s": [0.0, 0.0, 0.0]}},
        {"key": "sim/beacon/uav1", "payload": {"v": 1, "kind": "beacon", "vehicle_id": "uav1",
                                               "team": "uav", "t_s": "$t", "position_enu_m": FAR}},
        {"key": "picture/ugv/track/ugv3", "payload": {
            "v": 1, "kind": "track", "team": "ugv", "vehicle_id": "ugv3", "t_s": "$t",
            "position_enu_m": FAR, "neighbours": {}, "mode": "offboard", "armed": True,
            "healthy": True, "age_s": 0.0}},
]
#: What it may put, with values no receiver may believe.
ABSURD = [
        {"key": "sim/gnss/ugv2", "raw": '{"v": 1, "kind": "gnss", "vehicle_id": "ugv2", '
                                        '"source": "red", "power_dbm": -100.0, "position_enu_m": '
                                        '[NaN, 0.0, 0.0], "until_t_s": null, "t_s": 5.0}'},
        {"key": "sim/gnss/ugv5", "payload": _spoof("ugv5", [1e200, 0.0, 0.0])},
        {"key": "sim/gnss/uav3", "payload": _spoof("uav3", FAR) | {"power_dbm": "loud"}},
        {"key": "sim/gnss/uav4", "payload": _spoof("ugv1", FAR)},  # its key names another
]
#: A lie every receiver must take (finite, in the field, on its own key): a fix 1.4 km away.
JUMP = [{"key": "sim/gnss/ugv3", "payload": _spoof("ugv3", FAR)}]
#: Each drill: the puts of the red team (all from FROM_S to UNTIL_S, every 0.2 mission s).
#: Classes that leave each other's victims alone share a drill.
PLANS = {"boundary": FORGED + ABSURD + JUMP}


class HostileGcs:
    """A ground station on the planner's ``--mavlink-out`` that sends back what a forward
    must refuse: each of the team's frames it receives, reflected as it came (signed with
    the team key, from a vehicle's system id), and an unsigned COMMAND_LONG of its own."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.sent = {"reflected": 0, "unsigned": 0}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        command = gcs.command_long_encode(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          0, 0, 0, 0, 0, 0, 0).pack(gcs)  # disarm uav1
        while not self.stop.is_set():
            try:
                frame, forward = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            if self.sent["reflected"] < 50:
                self.sock.sendto(frame, forward)
                self.sock.sendto(command, forward)
                self.sent["reflected"] += 1
                self.sent["unsigned"] += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.sock.close()


class RedTeamDrill:
    """A secured drill and the red team's process joined to it; both stopped at the end.
    ``gcs``: a :class:`HostileGcs` on the UAV planner's ``--mavlink-out``."""

    def __init__(self, out: Path, plan: list[dict], gcs: bool = False) -> None:
        self.out = out
        self.gcs = HostileGcs() if gcs else None
        extra = ["--mavlink-out", f"udpout://127.0.0.1:{self.gcs.port}"] if gcs else []
        self.drill = Drill(out, UPDATES, "--speedup", SPEEDUP, *extra)
        self.plan_file = out.parent / f"{out.name}-plan.json"
        self.plan_file.write_text(json.dumps(
            [{"from_s": FROM_S, "until_s": UNTIL_S, "every_s": 0.2} | x for x in plan]))
        self.sent = out.parent / f"{out.name}-sent.jsonl"
        self.red: subprocess.Popen | None = None

    def play(self) -> tuple[int, str]:
        procs = self.out / "processes.json"
        wait_until(lambda: procs.exists() and "--zenoh-connect" in procs.read_text(),
                   timeout_s=90, what="the drill's children")
        argv = json.loads(procs.read_text())[0]["argv"]
        hub = argv[argv.index("--zenoh-connect") + 1]
        bundle = self.out / "security" / "adversary"
        self.red = subprocess.Popen(
            [sys.executable, str(HERE / "red_team.py"), "--config",
             str(bundle / "zenoh-adversary.json5"), "--connect", hub, "--plan",
             str(self.plan_file), "--log", str(self.sent), "--speedup", SPEEDUP],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        code, text = self.drill.wait()
        red_out, _ = self.red.communicate(timeout=60)
        assert "red team: on the mission clock" in red_out, red_out
        return code, text

    def stop(self) -> None:
        self.drill.kill()
        if self.gcs is not None:
            self.gcs.close()
        if self.red is not None and self.red.poll() is None:
            self.red.kill()
            self.red.wait()


@pytest.fixture(scope="module")
def red_team(tmp_path_factory):
    """``played(name)``: the drill attacked by the red team's plan ``name``, once."""
    runs: dict[str, tuple[int, str, dict, RedTeamDrill]] = {}
    started: list[RedTeamDrill] = []

    def played(name: str):
        if name not in runs:
            d = RedTeamDrill(tmp_path_factory.mktemp(name) / name, PLANS[name],
                             gcs=name == "boundary")
            started.append(d)
            code, text = d.play()
            runs[name] = (code, text, d.drill.results(), d)
        return runs[name]

    try:
        yield played
    finally:
        for d in started:
            d.stop()


def frozen_equilibrium(victim: str, from_update: int) -> float:
    """simulate's game of the case study with ``victim`` frozen (GPS-spoofed, planned
    still) from ``from_update`` to the end: the game such a drill plays."""
    mission = load_mission(CASE)
    spec = mission.game_spec().with_attacks(
        (AttackSpec(AttackKind.GPS, from_update, None, mission.vehicle_ids.index(victim)),))
    return float(play(spec, updates=UPDATES, with_team_optimal=False).lambda2[-1])


def assert_played_whole(code: int, text: str, doc: dict) -> None:
    """Every update played, no process exited, and the game ends (the best of its last
    ``JUDGED`` updates) where simulate's game with the jump's victim frozen from the update
    it was named ends (``KEPT_FRACTION`` of it at least), and no higher than the
    attack-free equilibrium beyond the spread between drills plus 3 GNSS noise floors (the
    frozen robot is held where its ranges put it, one noise floor off)."""
    assert len(doc["updates"]) == UPDATES and not missing_updates(doc), text
    assert doc["failures"] == [] and code in (0, 1), text
    assert all(not p["exits"] for p in doc["processes"]), doc["processes"]
    tol = DRILL_SPREAD + 3 * doc["noise_floor"]
    named = min(a["detected_update"] for a in doc["attacks"])
    low = KEPT_FRACTION * frozen_equilibrium("ugv3", named)
    ended = max(u["lambda2"] for u in doc["updates"][-JUDGED:])
    assert low <= ended <= (1 + tol) * EQUILIBRIUM, (low, ended, text)


def recorded(out: Path, key: str) -> list[dict]:
    """Every sample of ``key`` in the drill's recording (the drill is a receiver too)."""
    with (out / "drill.mcap").open("rb") as f:
        return [json.loads(m.data) for _, c, m in make_reader(f).iter_messages()
                if c.topic == key]


@pytest.mark.xdist_group("drills")
def test_nature_and_the_picture_cannot_be_forged_with_the_adversarys_credential(red_team):
    code, text, doc, d = red_team("boundary")
    sent = [json.loads(x) for x in d.sent.read_text().splitlines()]
    assert {s["key"] for s in sent} == {p["key"] for p in PLANS["boundary"]}  # it did try
    assert_played_whole(code, text, doc)
    # refused at every receiver's ingress (the ACL): nothing of it reached anyone, so
    # nothing was believed, nothing alerted, no process counted it
    assert all(s["position_enu_m"] != FAR for s in recorded(d.out, "sim/truth/uav2"))
    assert recorded(d.out, "sim/beacon/uav1") and all(
        s["position_enu_m"] != FAR for s in recorded(d.out, "sim/beacon/uav1"))
    assert all(s["position_enu_m"] != FAR for s in recorded(d.out, "picture/ugv/track/ugv3"))
    # nothing was believed: the only alerts are the jump's, on ugv3
    assert all(a["target"] == ["ugv3"] for a in doc["alerts"]) and doc["false_alarms"] == 0
    assert not any("truth" in k or "beacon" in k or "track" in k
                   for counts in doc["security"].values() for k, n in counts.items() if n)


@pytest.mark.xdist_group("drills")
def test_values_no_receiver_may_believe_are_refused_counted_and_named(red_team):
    code, text, doc, d = red_team("boundary")
    assert_played_whole(code, text, doc)
    sec = doc["security"]
    # each lie refused where it arrives, by the simulator hosting its victim, by reason
    ugv = {k: n for k, n in sec["ugv-sim"].items() if n}
    uav = {k: n for k, n in sec["uav-sim"].items() if n}
    assert any("malformed" in k for k in ugv), ugv  # the NaN does not even decode
    assert any("box" in k for k in ugv), ugv  # 1e200 m
    assert any("malformed" in k for k in uav), uav  # a power that is no number
    assert any("vehicle_id" in k for k in uav), uav  # a key naming uav4, a body ugv1
    # nothing got through: no fix moved, no alert (but the jump's on ugv3), nothing blamed
    assert all(a["target"] == ["ugv3"] for a in doc["alerts"]) and doc["false_alarms"] == 0
    # and the verdict says what was refused, where
    assert code == 1 and doc["verdict"] == "degraded", text
    reasons = doc["verdict_reasons"]
    assert any(r.startswith("security events at ugv-sim") for r in reasons), reasons
    assert any(r.startswith("security events at uav-sim") for r in reasons), reasons
    # a ground station on the UAV planner's forward sent back reflected and unsigned frames:
    # refused, counted by the planner, named in the verdict
    assert d.gcs.sent["reflected"] > 0, "the forward sent nothing to the ground station"
    uav = sec["uav-planner"]
    assert uav["forward_refused_reflected"] > 0 and uav["forward_refused_unsigned"] > 0, uav
    assert any(r.startswith("security events at uav-planner") for r in reasons), reasons
    assert all(r.startswith("security events at ") or "ugv3: implausible telemetry" in r
               for r in reasons), reasons
    assert "security events at ugv-sim" in text.strip().splitlines()[-1]  # the last line


@pytest.mark.xdist_group("drills")
def test_a_fix_that_is_no_position_is_named_and_its_robot_planned_where_it_holds(red_team):
    """A counterfeit 1.4 km away captures ugv3 from update 3 to the end. Its planner names it
    within one update, plans it frozen (not gone: it holds where it is, its radio still
    hears), and the game ends where simulate's game with ugv3 frozen ends; the drill scores it
    from the bus itself, though the red team reports nothing."""
    code, text, doc, d = red_team("boundary")
    assert_played_whole(code, text, doc)
    (row,) = doc["attacks"]  # found on sim/gnss/ugv3 by the drill: no report of it
    assert (row["kind"], row["target"], row["start_update"]) == ("gps", "ugv3", 3), row
    assert row["detected_as"] == "spoofing" and 3 <= row["detected_update"] <= 4, doc["alerts"]
    raised = [a for a in doc["alerts"] if a["active"]]
    assert raised and all(a["target"] == ["ugv3"] for a in raised), raised
    assert doc["false_alarms"] == 0
    # the verdict names what the planner refused, and no belief gone astray
    assert code == 1 and doc["verdict"] == "degraded", text
    reasons = doc["verdict_reasons"]
    assert any(r.startswith("ugv-planner reported: ugv3: implausible telemetry")
               for r in reasons), reasons
    assert not any(r.startswith("TRUE and BELIEVED") for r in reasons), reasons
