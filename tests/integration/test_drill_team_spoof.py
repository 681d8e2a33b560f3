"""A whole team spoofed in a drill: one counterfeit drags every UAV's fix at 0.5 m/s from
update 3 to the end (``--spoof-strategy team-drag``, the mission naming a UAV as the victim,
so the spoofer captures ``team:uav``). The team's own ranges stay consistent, the cross-team
ones do not: the UAV planner fits the common offset, tells from its vehicles' INS that its
own fixes moved, alerts every UAV, plans them shifted back and sends their setpoints in their
fix frame; the UGV planner blames none of its robots.

The case study for 16 updates at speedup 2 (secured, as every drill by default): the
network is still forming when the attack starts (every plan moves robots), and it nearly
reaches its equilibrium after the alert (at 12 updates it still grows fast, and the final
value moved with the timing of the last plans: 0.69-1.08 of simulate's over ten runs).
"""

from __future__ import annotations

import json

import pytest
from drill_helpers import CASE, Drill, missing_updates
from proc_helpers import console_script

from groundstation.believed import TEAM_OFFSET_EVIDENCE

pytestmark = [pytest.mark.integration, pytest.mark.drill, pytest.mark.xdist_group("drills")]

UPDATES, SPEEDUP, START = 16, "2", 3
ATTACK = f"""
[[attacks]]
kind = "gps"
start_update = {START}
target = "uav3"
"""
#: The alert comes once the offset stands out of the ranges of a formation in motion; the
#: single drag spoof's bound (test_drill_attacks.py). Measured: 3 updates in 3 of 3 runs (seeds 0-2).
DETECTED_WITHIN = 4
#: A calm drill of the same length ends at this fraction of simulate's attack-free game, at
#: the least: simulate is within 2% of its equilibrium at update 16 (5.584 of 5.699) and
#: drills end within 3.2% of it (test_drill.py), so 1 - 0.02 - 0.032 rounded down. Measured:
#: calm drills of 16 updates at speedup 2, seeds 1-3, 1.006-1.020; team-dragged 0.98-1.02.
CALM_DRILL_FRACTION = 0.95
#: What the attacked drill must keep of a calm drill's final TRUE lambda_2.
KEEP = 0.9


@pytest.fixture
def team_spoofed(tmp_path):
    mission = tmp_path / "team_spoof.toml"
    mission.write_text(CASE.read_text() + ATTACK)
    out = tmp_path / "drill"
    d = Drill(out, UPDATES, argv=[
        console_script("groundstation"), "drill", str(mission), "--out", str(out),
        "--updates", str(UPDATES), "--speedup", SPEEDUP, "--no-team-optimal",
        "--attack", "mission", "--spoof-strategy", "team-drag"])
    yield d
    d.kill()


def test_a_whole_team_spoofed_is_alerted_as_a_team_and_planned_around(team_spoofed):
    d = team_spoofed
    code, out = d.wait()
    assert code == 0, out
    doc = d.results()
    assert missing_updates(doc) == [], doc["updates"]  # the drill plays every update
    assert doc["spoof_strategy"] == "team-drag"
    assert "spoof uav1-uav2-uav3-uav4-uav5-uav6 (drag)" in (
        d.out / "logs" / "gps-spoofer1.log").read_text()
    uavs = [v for v in doc["vehicles"] if v.startswith("uav")]
    rows = doc["attacks"]
    assert sorted(r["target"] for r in rows) == uavs, rows  # a spoof of each UAV, to the end
    for r in rows:
        assert (r["start_update"], r["end_update"]) == (START, None), r
        assert r["detected_as"] == "spoofing", (r, doc["alerts"])
        assert START <= r["detected_update"] <= START + DETECTED_WITHIN, (r, doc["alerts"])
    raised = [a for a in doc["alerts"] if a["active"]]
    assert all(a["kind"] == "spoofing" and a["target"][0] in uavs for a in raised), raised
    assert not [a for a in raised if a["team"] == "ugv"], raised  # no UGV blamed
    assert doc["false_alarms"] == 0, doc["alerts"]
    team_wide = [a for a in raised if TEAM_OFFSET_EVIDENCE in a["evidence"]]
    assert team_wide, raised
    # one alert per robot, whoever found it: a UAV the per-robot detector named before the
    # team's offset stood out keeps that alert (its plan follows the team's offset all the
    # same); every other UAV is named by the team-wide alert
    first_team_s = min(a["t_s"] for a in team_wide)
    named_before = {a["target"][0] for a in raised if a["t_s"] < first_team_s}
    assert {a["target"][0] for a in team_wide} | named_before == set(uavs), raised
    # planned around, not frozen: the UAV planner keeps moving its UAVs after the alert
    detected = max(r["detected_update"] for r in rows)
    plans = [json.loads(line) for line in (d.out / "uav" / "plan_uav.jsonl").read_text().splitlines()]
    after = [p for p in plans if p["k"] > detected]
    assert after and all(set(p["setpoints"]) == set(uavs) for p in after), after
    # the network keeps what a calm drill reaches (each row's fraction is of simulate's
    # attack-free game over the same updates)
    fraction = rows[0]["final_fraction"]
    assert fraction >= KEEP * CALM_DRILL_FRACTION, (fraction, doc["final_lambda2"])
