"""The drill as operators run it: real processes on loopback, faults, no orphans."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from drill_helpers import (  # noqa: F401 (Drill, descendants_alive: imported from here too)
    CASE,
    ROOT,
    Drill,
    assert_missing_updates_reported,
    descendants_alive,
    missing_updates,
)
from drill_oracle import case_study
from mcap_schemas import validate_mcap
from proc_helpers import console_script

#: Drills run one at a time (one xdist worker): each is five processes on a 2-core machine;
#: the tests that run none (bad input) are not held to that.
pytestmark = pytest.mark.integration

#: README, benchmarks: five drills of the case study ended within -3.2% .. +0.6% of
#: simulate's 5.699: how far timing alone (telemetry and picture lag behind the robots
#: that still move, on a busy machine) moves one drill's lambda_2.
DRILL_SPREAD = 0.032


def belief_tolerance(noise_floor: float) -> float:
    """Relative tolerance of BELIEVED against TRUE lambda_2 of one drill.

    The belief is one draw of the GNSS noise (its relative standard deviation is the
    run's own ``noise_floor``, about 0.9-1.2%): 3 of them, plus the documented spread
    between drills for the lag of the picture behind the robots still moving.
    """
    return 3.0 * noise_floor + DRILL_SPREAD


@pytest.fixture
def drill(tmp_path):
    started: list[Drill] = []

    def start(updates: int, *extra: str, name: str = "drill") -> Drill:
        d = Drill(tmp_path / name, updates, *extra)
        started.append(d)
        return d

    yield start
    for d in started:
        d.kill()


def separation_margin_m(gnss_noise_m: float) -> float:
    """How far below ``min_separation_m`` two TRUE robots of a team may come.

    The planner keeps separation between its setpoints, but a robot is driven by its
    GNSS fix, not its truth, and it holds (offboard loss, a "kept" plan) a point taken
    from one fix: each robot sits off its intended point by one fix's noise (sigma per
    axis), so a pair's distance is off by N(0, 2 sigma^2) along their line. Five of those
    standard deviations, about 14 cm at the RTK-grade 2 cm (drills measured 2-5 cm); the
    critically damped position controller does not overshoot and its jitter from the
    noisy fix is about 2 mm.
    """
    return 5.0 * np.sqrt(2.0) * gnss_noise_m


def recorded_truth(mcap_path: Path) -> dict[tuple[str, float], dict[str, np.ndarray]]:
    """Read drill.mcap whole: every message must validate against its recorded JSON Schema;
    returns the TRUE positions of ``sim/truth/*`` by (team, mission time) of the tick."""
    import jsonschema
    from mcap.reader import make_reader

    validators: dict[int, jsonschema.Draft202012Validator] = {}
    ticks: dict[tuple[str, float], dict[str, np.ndarray]] = defaultdict(dict)
    counts: dict[str, int] = defaultdict(int)
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        for channel in reader.get_summary().channels.values():
            assert channel.schema_id != 0, channel.topic
            # the Zenoh traffic is JSON; the Foxglove scene (/scene, /tf, ...) protobuf, with
            # the well-known schemas (validated by mcap_schemas.validate_mcap below)
            assert channel.message_encoding == ("protobuf" if channel.topic.startswith("/")
                                                and channel.topic != "/lambda2" else "json")
        for schema, channel, message in reader.iter_messages():
            if channel.topic.startswith("/"):
                continue
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            payload = json.loads(message.data)
            errors = [e.message for e in validators[schema.id].iter_errors(payload)]
            assert errors == [], (channel.topic, schema.name, errors, payload)
            counts[channel.topic.split("/")[0]] += 1
            if channel.topic.startswith("sim/truth/"):
                ticks[(payload["team"], payload["t_s"])][payload["vehicle_id"]] = \
                    np.array(payload["position_enu_m"])
    assert set(counts) == {"swarm", "picture", "sim"}, counts
    return ticks


def assert_teams_kept_separation(mcap_path: Path) -> None:
    """No two TRUE robots of one team ever closer than the team's separation minus the margin."""
    mission = case_study(CASE)
    closest: dict[str, float] = {}
    for (team, _t), positions in recorded_truth(mcap_path).items():
        for a, b in itertools.combinations(sorted(positions), 2):
            d = float(np.linalg.norm(positions[a] - positions[b]))
            closest[team] = min(closest.get(team, np.inf), d)
    assert sorted(closest) == sorted(t.name for t in mission.teams), closest
    for team in mission.teams:
        floor = team.min_separation_m - separation_margin_m(team.gnss_noise_m)
        assert closest[team.name] >= floor, (team.name, closest[team.name], team.min_separation_m)


@pytest.mark.xdist_group("drills")
def test_drill_writes_results_tlogs_and_mcap_and_keeps_separation(calm_drill):
    d, code, out = calm_drill, calm_drill.code, calm_drill.text  # conftest.py: make demo
    assert code == 0, out
    assert descendants_alive(d.out) == []
    doc = json.loads((d.out / "results.json").read_text())
    assert [u["k"] for u in doc["updates"]] == list(range(1, 21))
    assert len(doc["lambda2_truth"]) == 20 and len(doc["lambda2_believed"]) == 20
    assert doc["lambda2_truth"][-1] > 3 * doc["initial_lambda2"]
    assert 0.0 < doc["noise_floor"] < 0.05, doc["noise_floor"]
    assert doc["lambda2_believed"][-1] == pytest.approx(
        doc["lambda2_truth"][-1], rel=belief_tolerance(doc["noise_floor"]))
    # every update was played; a step is kept (none acceptable) at the equilibrium, and
    # before it at most once: on a slow host a snapshot taken while the robots still move
    # can leave no acceptable step (measured once in a whole suite at 580 s), a stall cannot
    conv = doc["converged_at"]
    assert conv is not None, doc["lambda2_truth"]
    assert all(u["status"] in ("moved", "shrunk", "kept") for u in doc["updates"]), doc["updates"]
    early = [u["k"] for u in doc["updates"] if u["status"] == "kept" and u["k"] <= conv]
    assert len(early) <= 1, doc["updates"]
    assert doc["failures"] == []
    # no adversary played: the planners' detectors, on noisy radios, raise nothing
    assert doc["attacks"] == [] and doc["alerts"] == [] and doc["false_alarms"] == 0
    for k in range(1, 7):
        assert (d.out / "uav" / f"uav{k}.tlog").stat().st_size > 0
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(d.out / "uav" / "uav1.tlog"))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= types
    from mcap.reader import make_reader

    with open(d.out / "drill.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert any(t.startswith("swarm/ugv/") for t in topics)
    assert any(t.startswith("picture/uav/") for t in topics)
    assert any(t.startswith("sim/truth/") for t in topics)
    assert_teams_kept_separation(d.out / "drill.mcap")
    scene = validate_mcap(d.out / "drill.mcap")  # every channel, protobuf ones included
    assert scene["/scene"] > 0 and scene["/lambda2"] > 0 and scene["/location/ugv6"] > 0
    for name in ("uav-sim", "ugv-sim", "uav-planner", "ugv-planner"):
        assert (d.out / "logs" / f"{name}.log").exists()
    assert (d.out / "fig2b_lambda2.png").exists() and (d.out / "truth_vs_belief.png").exists()


def kill_group(pid: int) -> None:
    os.killpg(pid, signal.SIGKILL)


def plan_records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.mark.xdist_group("drills")
def test_ugv_simulator_killed_mid_drill(drill):
    mission = case_study(CASE)
    ugvs = list(mission.team("ugv").vehicle_ids)
    d = drill(10, "--speedup", "2")  # slow enough for the 3 s telemetry timeout to show
    d.wait_for_update(3)  # 6 slots (6 wall s) before the UAVs' last move, twice the 3 s timeout
    kill_group(d.children()["ugv-sim"]["pid"])
    code, out = d.wait()
    assert code == 1, out
    assert "FAILURE: ugv-sim exited" in out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert doc["verdict"] == "failed" and any(
        r.startswith("ugv-sim exited with code -9") for r in doc["verdict_reasons"]), doc
    assert out.rstrip().splitlines()[-1].startswith("drill paper-case-study: verdict failed (")
    assert [u["k"] for u in doc["updates"]] == list(range(1, 11))  # the drill played on
    assert any("ugv-sim exited" in f for f in doc["failures"])
    # the UGV planner treats its robots as lost: it says so and sends them nothing
    ugv_plans = plan_records(d.out / "ugv" / "plan_ugv.jsonl")
    assert [p["k"] for p in ugv_plans] == [2, 4, 6, 8, 10], ugv_plans
    assert ugv_plans[0]["lost"] == []
    assert ugv_plans[-1]["lost"] == ugvs and ugv_plans[-1]["setpoints"] == {}, ugv_plans[-1]
    assert f"lost: {', '.join(ugvs)}" in (d.out / "logs" / "ugv-planner.log").read_text()
    assert doc["updates"][-1]["lost"] == ugvs
    # the UAV planner played its last slot over the UAVs alone: its lambda2 before the move
    # is that of the UAV layer (UGVs removed), not of the network with the UGVs where they
    # were left (positions: the drill's truth at the end of update 8)
    uav_plans = plan_records(d.out / "uav" / "plan_uav.jsonl")
    assert [p["k"] for p in uav_plans] == [1, 3, 5, 7, 9]
    x8 = np.array(doc["updates"][7]["positions"])
    alone, with_ugvs = mission.lambda2(x8, removed=tuple(ugvs)), mission.lambda2(x8)
    tol = belief_tolerance(doc["noise_floor"])
    before = uav_plans[-1]["lambda2_before"]
    assert before == pytest.approx(alone, rel=tol), (before, alone, with_ugvs)
    assert abs(before - alone) < abs(before - with_ugvs), (before, alone, with_ugvs)
    # the score: TRUE and BELIEVED lambda2 over the remaining vehicles, which stay connected
    x = np.array(doc["updates"][-1]["positions"])
    uav_only = mission.lambda2(x, removed=tuple(ugvs))
    assert uav_only > 0
    assert doc["updates"][-1]["lambda2_truth"] == pytest.approx(uav_only)
    assert doc["updates"][-1]["lambda2_believed"] == pytest.approx(uav_only, rel=tol)


@pytest.mark.xdist_group("drills")
def test_planner_killed_and_restarted(drill):
    d = drill(24, "--speedup", "3", name="restarted")  # room to rejoin and converge
    d.wait_for_update(5)
    kill_group(d.children()["ugv-planner"]["pid"])
    code, out = d.wait()
    assert "ugv-planner exited with code -9; restarting it" in out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert doc["processes"][[p["name"] for p in doc["processes"]].index("ugv-planner")]["restarts"] == 1
    log = (d.out / "logs" / "ugv-planner.log").read_text()
    joined = re.search(r"joining the game at update (\d+)", log)
    assert joined, log
    # the UGV slots between the kill and the rejoin were not played: the drill says so (exit 1)
    assert all(k < int(joined.group(1)) and k % 2 == 0 for k in missing_updates(doc)), doc["updates"]
    if missing_updates(doc):
        assert_missing_updates_reported(code, out, doc)
    # a planner that had to be restarted is a degraded drill, whatever the game reached
    assert code == 1, out
    assert doc["verdict"] in ("degraded", "failed") and \
        "ugv-planner restarted 1 time" in doc["verdict_reasons"], doc["verdict_reasons"]
    # the game still ends where simulate's does (the golden file's attack-free run), within
    # the documented spread between drills plus GNSS noise
    golden = json.loads((ROOT / "tests" / "golden" / "case_study_attack_all.json").read_text())
    reference = golden["runs"]["none"]["lambda2"][-1]
    tol = DRILL_SPREAD + 3 * doc["noise_floor"]
    assert doc["final_lambda2"] == pytest.approx(reference, rel=tol), (reference, doc["lambda2_truth"])


@pytest.mark.parametrize("text, needle", [
    (None, "cannot read"),
    ('name = "x"\n[game]\nupdates = "many"\n', "links"),
])
def test_drill_on_a_bad_mission_is_one_line_exit_2(tmp_path, text, needle):
    mission = tmp_path / "mission.toml"
    if text is not None:
        mission.write_text(text)
    out = tmp_path / "out"
    p = subprocess.run([console_script("groundstation"), "drill", str(mission), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert p.stderr.startswith(f"groundstation: error: {mission}: "), p.stderr
    assert needle in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert not out.exists()  # nothing was started, nothing written


@pytest.mark.xdist_group("drills")
def test_a_drill_with_20_percent_c2_loss_reaches_simulates_equilibrium(drill):
    d = drill(20, "--speedup", "3", "--c2-loss", "0.2")
    code, out = d.wait()
    doc = d.results()
    # on a loaded host a UAV may refuse OFFBOARD for over 2 s around the start (its setpoints
    # not fresh through the 20% loss; seen in 2 of 3 full-suite runs, never alone): the
    # planner reports it and the drill is degraded for that, and for nothing else
    start_refusal = "command 176 refused with MAV_RESULT 2 for over 2 s"
    assert all(start_refusal in r for r in doc["verdict_reasons"]), out
    assert code == (1 if doc["verdict_reasons"] else 0), out
    assert doc["c2_loss"] == 0.2
    assert doc["alerts"] == [], doc["alerts"]  # lost datagrams are no attack
    # every update is played, and the game ends where simulate's does (the golden file's
    # attack-free run) within the spread between drills plus GNSS noise. Whether it is
    # declared converged by update 20 is not asserted: a plan on positions a lost frame left
    # old can dip lambda_2 for an update (one run in six did: 3.61 -> 3.57 at update 12),
    # and the round-based equilibrium rule then waits a round longer
    assert all(u["status"] in ("moved", "shrunk", "kept") for u in doc["updates"]), doc["updates"]
    golden = json.loads((ROOT / "tests" / "golden" / "case_study_attack_all.json").read_text())
    reference = golden["runs"]["none"]["lambda2"][-1]
    tol = DRILL_SPREAD + 3 * doc["noise_floor"]
    assert doc["final_lambda2"] == pytest.approx(reference, rel=tol), (reference, doc["lambda2_truth"])
    assert doc["lambda2_believed"][-1] == pytest.approx(
        doc["lambda2_truth"][-1], rel=belief_tolerance(doc["noise_floor"]))


@pytest.mark.xdist_group("drills")
def test_ctrl_c_stops_every_child_and_keeps_what_was_played(drill):
    d = drill(20, "--speedup", "5")
    d.wait_for_update(3)
    os.kill(d.proc.pid, signal.SIGINT)
    code, out = d.wait(timeout=60)
    assert code == 130, out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert doc["interrupted"] is True
    assert 3 <= len(doc["updates"]) < 20
