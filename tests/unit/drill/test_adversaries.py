"""The drill's adversary side: command lines of the attacks, what the reports put in force."""

from pathlib import Path

from groundstation.drill.adversaries import (
    AdversaryLog,
    adversary_argv,
    adversary_children,
    blamed_lines,
    resolutions,
    score_attacks,
)
from groundstation.mission import parse_mission
from groundstation.model.attacks import AttackKind
from groundstation.model.faults import Faults
from groundstation.model.schedule import AttackSpec
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import AdversaryReport

ROOT = Path(__file__).resolve().parents[3]
TEXT = (ROOT / "missions" / "paper_case_study.toml").read_text()
ATTACKS = """
[[attacks]]
kind = "gps"
start_update = 3
[[attacks]]
kind = "jam"
start_update = 5
duration_updates = 2
target = ["uav1", "ugv4"]
[[attacks]]
kind = "dos"
start_update = 7
target = "ugv2"
"""
MISSION = parse_mission(TEXT + ATTACKS, "attacked.toml")
IDS = MISSION.vehicle_ids


def test_each_attack_is_its_adversary_process_with_its_window():
    children = adversary_children(MISSION, lambda name: f"/bin/{name}", ["--speedup", "5"],
                                  Path("/tmp/logs"))
    assert [c.name for c in children] == ["gps-spoofer1", "jam-jammer2", "dos-jammer3"]
    assert all(c.finishes and not c.restartable for c in children)
    spoof, jam, dos = (c.argv for c in children)
    assert spoof == ["/bin/sim-vehicles", "spoofer", "attacked.toml", "--name", "gps-spoofer1",
                     "--victim", "worst", "--start-update", "3", "--strategy", "hold",
                     "--speedup", "5"]
    assert jam[1:] == ["jammer", "attacked.toml", "--name", "jam-jammer2", "--mode", "link",
                       "--target", "uav1-ugv4", "--start-update", "5", "--duration-updates", "2",
                       "--speedup", "5"]
    assert dos[1:7] == ["jammer", "attacked.toml", "--name", "dos-jammer3", "--mode", "node"]
    assert dos[dos.index("--target") + 1] == "ugv2"
    assert adversary_argv(AttackSpec(AttackKind.DOS, 1, None, 9), MISSION, str, [])[6] == IDS[9]


def report(source, action, targets, active=True, t_s=10.0, since=9.0, until=None):
    return encode(AdversaryReport(source, action, tuple(targets), active, t_s, since, until, "", {}))


def test_reports_put_attacks_in_force_for_their_interval_on_the_mission_clock():
    now = [100.0]
    log = AdversaryLog(IDS, stale_s=3.0, wall=lambda: now[0])
    log.on_sample("k", report("jam1", "jam_link", ["uav1", "ugv4"]))
    log.on_sample("k", report("jam2", "flood_node", ["ugv2"], until=14.0))
    log.on_sample("k", report("spoof", "spoof", ["uav3"], since=None))  # waiting for its window
    log.on_sample("k", b"not json")
    assert log.dropped == 1
    uav1, ugv4, ugv2 = (IDS.index(v) for v in ("uav1", "ugv4", "ugv2"))
    assert log.in_force(8.9) == []  # before both started
    assert set(log.in_force(13.0)) == {(AttackKind.JAM, (uav1, ugv4)), (AttackKind.DOS, ugv2)}
    assert AdversaryLog.faults(log.in_force(13.0)) == Faults(cut_links=[(uav1, ugv4)], removed=[ugv2])
    assert log.in_force(14.0) == [(AttackKind.JAM, (uav1, ugv4))]  # the flood's planned end
    log.on_sample("k", report("jam1", "jam_link", ["uav1", "ugv4"], False, 16.0, until=15.5))
    assert log.in_force(15.0) == [(AttackKind.JAM, (uav1, ugv4))]  # it said it stopped at 15.5
    assert log.in_force(15.6) == []
    log.on_sample("k", report("jam3", "jam_link", ["uav2", "uav3"], t_s=20.0, since=19.0))
    now[0] += 4.0  # jam3 falls silent: a killed jammer's noise ended when it was last heard
    assert log.in_force(19.5) != [] and log.in_force(20.5) == []


def test_resolutions_follow_what_was_in_force_per_update():
    jam = (AttackKind.JAM, (0, 9))
    per_update, played = resolutions(MISSION.attacks, [[], [jam], [jam], []])
    assert [len(r) for r in per_update] == [0, 1, 1, 0]
    (a,) = played
    assert a.kind is AttackKind.JAM and a.target == (0, 9) and a.chosen == "named"
    assert per_update[1][0] is per_update[2][0] is a
    # an attack the mission did not ask for gets a spec from the update it was seen first
    per_update, played = resolutions((), [[], [(AttackKind.DOS, 4)]])
    assert played[0].spec.start_update == 2 and played[0].chosen == "worst"


class Alert:  # the fields of a picture Alert that the score reads
    def __init__(self, k, kind, targets, active=True):
        self.k, self.kind, self.targets, self.active = k, kind, tuple(targets), active
        self.t_s, self.team, self.evidence, self.text = 2.0 * k, "uav", {"residual_m": 1.0}, ""


def test_score_names_drop_detection_and_false_alarms_from_the_record():
    jam = (AttackKind.JAM, (IDS.index("uav1"), IDS.index("ugv4")))
    lam = [1.0, 2.0, 3.0, 1.5, 1.2, 2.5, 2.9, 3.0]  # TRUE lambda_2 per update
    in_force = [[], [], [jam], [jam], [jam], [], [], []]
    per_update, played = resolutions(MISSION.attacks, in_force)
    entry = {"kind": "jam", "target": ["uav1", "ugv4"]}
    doc = {"vehicles": list(IDS), "initial_lambda2": 0.5, "final_lambda2": lam[-1],
           "updates": [{"k": k, "lambda2": x, "attacks": [entry] if r else []}
                       for k, (x, r) in enumerate(zip(lam, per_update, strict=True), start=1)]}
    alerts = [Alert(4, "jamming", ["ugv4", "uav1"]),      # right, one update late
              Alert(7, "jamming", ["uav1", "ugv4"]),      # within the 2-update grace: right
              Alert(8, "jamming", ["uav1", "ugv4"], False),  # a clearance is no alarm
              Alert(2, "flooding", ["ugv2"]),             # nothing of the kind in force
              Alert(6, "spoofing", ["uav1"])]             # wrong kind
    (a,) = played
    score = score_attacks(doc, played, alerts, {a: {"drop": 1.6, "final": 3.1}}, 3.2)
    (row,) = score["attacks"]
    assert row["start_update"] == 3 and row["end_update"] == 5
    assert row["detected_update"] == 4 and row["detected_as"] == "jamming"
    assert row["lambda2_truth_drop"] == 2.0 - 1.2  # just before it minus its minimum during it
    assert row["final_fraction"] == 3.0 / 3.2 and row["predicted"] == {"drop": 1.6, "final": 3.1}
    assert score["false_alarms"] == 2
    assert [x["update"] for x in score["alerts"]] == [4, 7, 8, 2, 6]
    assert [x["false_alarm"] for x in score["alerts"]] == [False, False, False, True, True]
    assert blamed_lines(score) == [
        "the uav planner blamed ugv2 (flooding, update 2) with no such attack on it",
        "the uav planner blamed uav1 (spoofing, update 6) with no such attack on it"]


def test_the_prediction_is_simulates_game_of_the_attack_updates_0_to_n():
    """simulate's game of the drill's DoS (updates 4-6): its lambda_2 at updates 0..n,
    the attack-free game's until the attack starts (an attack cannot change the past), and
    its drop and final read off that series."""
    from groundstation.drill.adversaries import predict
    from groundstation.model.game import play

    calm_mission = parse_mission(TEXT, "calm.toml")
    spec = calm_mission.game_spec()
    n, dos = 8, (AttackKind.DOS, IDS.index("ugv2"))
    in_force = [[], [], [], [dos], [dos], [dos], [], []]
    per_update, played = resolutions(
        (AttackSpec(AttackKind.DOS, 4, 3, IDS.index("ugv2")),), in_force)
    entry = {"kind": "dos", "target": "ugv2"}
    doc = {"vehicles": list(IDS),
           "updates": [{"k": k, "attacks": [entry] if r else []}
                       for k, r in enumerate(per_update, start=1)]}
    predicted, calm_final = predict(spec, doc, played)
    (a,) = played
    series = predicted[a]["lambda2"]
    calm = play(spec.with_attacks(()), updates=n, with_team_optimal=False)
    assert len(series) == n + 1 and series[0] == calm.initial_lambda2
    assert series[1:4] == [float(x) for x in calm.lambda2[:3]]
    assert series[4] < calm.lambda2[3]  # ugv2 removed at update 4
    assert predicted[a]["drop"] == series[3] - min(series[4:7])
    assert predicted[a]["final"] == series[-1] and calm_final == calm.lambda2[-1]


def test_a_team_spoof_is_one_spoofer_on_the_targets_team_and_a_spoof_of_each_vehicle():
    spoof = MISSION.attacks[0]  # gps from update 3, worst
    argv = adversary_argv(spoof, MISSION, str, [], "s", "team-drag")
    assert argv[argv.index("--victim") + 1] == "team:worst"  # the worst victim's team
    assert argv[argv.index("--strategy") + 1] == "drag"
    named = AttackSpec(AttackKind.GPS, 3, None, IDS.index("ugv2"))
    argv = adversary_argv(named, MISSION, str, [], "s", "team-hold")
    assert argv[argv.index("--victim") + 1] == "team:ugv"
    assert argv[argv.index("--strategy") + 1] == "hold"
    log = AdversaryLog(IDS, wall=lambda: 0.0)
    uavs = [v for v in IDS if v.startswith("uav")]
    log.on_sample("k", report("spoof", "spoof", uavs))
    assert log.in_force(10.0) == sorted([(AttackKind.GPS, IDS.index(v)) for v in uavs], key=str)
    log.on_sample("k", report("odd", "spoof", ["uav1", "nobody"]))  # an unknown target: nothing
    assert len(log.in_force(10.0)) == len(uavs)
