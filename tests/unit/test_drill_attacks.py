"""The drill's adversary side: command lines of the attacks, what the reports put in force."""

from pathlib import Path

from groundstation.drill_attacks import AdversaryLog, adversary_argv, adversary_children, resolutions
from groundstation.mission import parse_mission
from groundstation.model.schedule import AttackSpec
from groundstation.model.vocab import AttackKind
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import AdversaryReport

ROOT = Path(__file__).resolve().parents[2]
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
    assert spoof == ["/bin/sim-vehicles", "spoofer", "attacked.toml", "--victim", "worst",
                     "--start-update", "3", "--speedup", "5"]
    assert jam[1:] == ["jammer", "attacked.toml", "--mode", "link", "--target", "uav1-ugv4",
                       "--start-update", "5", "--duration-updates", "2", "--speedup", "5"]
    assert dos[1:5] == ["jammer", "attacked.toml", "--mode", "node"]
    assert dos[dos.index("--target") + 1] == "ugv2"
    assert adversary_argv(AttackSpec(AttackKind.DOS, 1, None, 9), MISSION, str, [])[6] == IDS[9]


def report(source, action, targets, active=True, t_s=10.0):
    return encode(AdversaryReport(source, action, tuple(targets), active, t_s, 9.0, None, "", {}))


def test_reports_put_attacks_in_force_until_they_stop_or_fall_silent():
    now = [100.0]
    log = AdversaryLog(IDS, stale_s=3.0, wall=lambda: now[0])
    log.on_sample("k", report("jam1", "jam_link", ["uav1", "ugv4"]))
    log.on_sample("k", report("jam2", "flood_node", ["ugv2"]))
    log.on_sample("k", report("spoof", "spoof", ["uav3"]))
    log.on_sample("k", b"not json")
    assert log.dropped == 1
    uav1, ugv4, ugv2, uav3 = (IDS.index(v) for v in ("uav1", "ugv4", "ugv2", "uav3"))
    assert set(log.in_force()) == {(AttackKind.JAM, (uav1, ugv4)), (AttackKind.DOS, ugv2),
                                   (AttackKind.GPS, uav3)}
    assert AdversaryLog.faults(log.in_force()) == ([(uav1, ugv4)], [ugv2])
    log.on_sample("k", report("jam2", "flood_node", ["ugv2"], active=False))
    now[0] += 2.0
    assert (AttackKind.DOS, ugv2) not in log.in_force()  # it said it stopped
    now[0] += 2.0  # the other two are 4 s old: a killed adversary's attack lapses
    assert log.in_force() == []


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
