"""A whole team spoofed, as a planner's Watch sees it scan after scan: the common offset is
found on the spoofed team's robots only, attributed by the planner's own vehicles' motion,
planned shifted back (not frozen), and the setpoints are sent in the fix frame.

The field is written out here: a compact two-layer formation of the case study's 12 robots
(UAVs 2.5 m above two rows of UGVs), tables from the TRUE positions through the link law
with the radios' noise, the UAV fixes dragged by one counterfeit at 0.5 m/s while their
controllers hold them (the bodies stay, the INS reports no motion)."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.believed import TEAM_OFFSET_EVIDENCE, Observed, alerted
from groundstation.mission import load_mission
from groundstation.model.links import weight_matrix
from groundstation.planner.alerts import CONFIRM_S, Finding
from groundstation.planner.defence import Watch, defend, detect_attacks
from groundstation.planner.team_spoof import in_fix_frame
from groundstation.protocol.picture import Alert
from groundstation.protocol.vocab import AlertKind

ROOT = Path(__file__).resolve().parents[3]
NOISE = 0.02
DRAG_M_S = 0.5
HEADING = np.array([0.8, 0.6, 0.0])
SCAN_S = 0.25  # the planner's scans, 4 per mission second
START_S = 1.0  # the counterfeit starts here and grows at DRAG_M_S
UAV = [[2.0 * i, 0.6 * (i % 2), 2.5] for i in range(6)]
UGV = [[2.0 * i + 1.0, 2.0 * (i % 2) - 0.4, 0.0] for i in range(6)]
TRUTH = np.array(UAV + UGV)
#: The offset tracked by the latest scan: the tables lag the fixes by up to a scan (the
#: counterfeit moves DRAG_M_S x SCAN_S meanwhile) and each range is good to a few cm.
TRACK_M = DRAG_M_S * SCAN_S + 0.1


@pytest.fixture(scope="module")
def spec():
    return load_mission(ROOT / "missions" / "paper_case_study.toml").game_spec()


def offset_at(t_s):
    return HEADING * DRAG_M_S * max(t_s - START_S, 0.0)


def observe(spec, t_s, rng, own):
    """Every vehicle as a planner of team ``own`` observes it at ``t_s``: its own with the
    INS velocity (zero: the bodies are held), the other team's from the picture."""
    ids, team = spec.vehicle_ids, spec.team_array
    w = weight_matrix(TRUTH, team, spec.links)
    q = np.where(w > 0, np.clip(w + rng.normal(0, NOISE, w.shape), 0.0, 1.0), 0.0)
    fix = TRUTH + rng.normal(0.0, 0.02, TRUTH.shape)
    fix[team == 0] += offset_at(t_s)
    return {v: Observed(tuple(fix[i]), {ids[j]: float(q[i, j]) for j in range(len(ids))
                                        if q[i, j] > 0 and j != i}, True, 0.0,
                        (0.0, 0.0, 0.0) if spec.team_names[team[i]] == own else None)
            for i, v in enumerate(ids)}


def run(spec, own, until_s=4.0, seed=0):
    rng = np.random.default_rng(seed)
    watch = Watch(spec, detect_attacks, NOISE)
    raised = []
    for t in np.arange(0.0, until_s + 1e-9, SCAN_S):
        new, _ = watch.scan(observe(spec, t, rng, own), float(t), int(t // 2) + 1)
        raised += [(float(t), f) for f in new]
    return watch, raised


def test_the_spoofed_team_is_found_as_a_whole_and_followed_as_it_drifts(spec):
    watch, raised = run(spec, "uav")
    uavs = {v for v in spec.vehicle_ids if v.startswith("uav")}
    assert {f.targets[0] for _, f in raised} == uavs, raised  # every UAV, no UGV
    assert all(f.kind is AlertKind.SPOOFING and f.offset_enu_m is not None for _, f in raised)
    assert all(TEAM_OFFSET_EVIDENCE in f.evidence for _, f in raised)
    # raised once the offset outgrew the planner's floor and the confirmation ran: the
    # counterfeit needs (OFFSET_FLOOR_M 0.3 m + 4.5 sigmas along it) / 0.5 m/s, then CONFIRM_S
    first = min(t for t, _ in raised)
    assert START_S < first <= START_S + 1.5 + CONFIRM_S + 2 * SCAN_S, first
    for f in watch.active:
        assert np.linalg.norm(np.subtract(f.offset_enu_m, offset_at(4.0))) < TRACK_M, f
    # planned shifted back to the TRUE frame and free to move, not frozen
    obs = observe(spec, 4.0, np.random.default_rng(9), "uav")
    view = defend(spec, obs, watch.active)
    uav = [i for i, v in enumerate(spec.vehicle_ids) if v in uavs]
    assert np.abs(view.positions_m[uav] - TRUTH[uav]).max() < TRACK_M + 0.1
    assert view.faults.frozen == ()


def test_the_honest_team_attributes_the_offset_to_the_other_and_blames_none_of_its_own(spec):
    watch, raised = run(spec, "ugv")
    # the UGV planner's vehicles move as their INS says: the UAVs' fixes moved; it publishes
    # no alert about them (only its own robots' alerts go out) but plans them shifted back
    assert raised and all(f.targets[0].startswith("uav") for _, f in raised), raised
    offsets = [f.offset_enu_m for f in watch.active]
    assert offsets and all(np.linalg.norm(np.subtract(o, offset_at(4.0))) < TRACK_M
                           for o in offsets), offsets


def test_no_drag_no_finding(spec):
    rng = np.random.default_rng(3)
    watch = Watch(spec, detect_attacks, NOISE)
    for t in np.arange(0.0, 4.0, SCAN_S):
        obs = observe(spec, 0.0, rng, "uav")  # offset_at(0) = 0: an honest field
        assert watch.scan(obs, float(t), 1) == ([], [])


def test_a_team_offset_alert_freezes_no_one_on_the_other_side(spec):
    team = Alert("uav", 5.0, 3, AlertKind.SPOOFING, ("uav2",), True,
                 {TEAM_OFFSET_EVIDENCE: 1.2}, "team offset")
    alone = Alert("uav", 5.0, 3, AlertKind.SPOOFING, ("uav3",), True, {"residual_m": 1.0}, "")
    assert alerted([team, alone], spec).frozen == (spec.vehicle_ids.index("uav3"),)


def test_setpoints_go_out_in_the_fix_frame_and_tracks_come_back_from_it():
    desired, offset = (1.0, 2.0, 3.0), (0.5, -0.25, 0.0)
    sent = in_fix_frame(desired, offset)
    assert sent == (1.5, 1.75, 3.0)
    assert in_fix_frame(sent, offset, -1.0) == desired
    assert in_fix_frame(desired, None) == desired
    f = Finding(AlertKind.SPOOFING, ("uav1",), offset_enu_m=offset)
    assert f.key == (AlertKind.SPOOFING, ("uav1",))


def test_a_jumping_fix_of_a_vehicle_at_rest_by_its_ins_gets_no_slack(spec):
    # a fast lie (the fix jumps 1 m while the body, by its INS, stays) must not widen its own
    # tolerance; without a reported velocity the track follows the fix, as before; and a
    # body that moves while its fix stays (a hold lie) gets none either (the smaller motion)
    from groundstation.planner.defence import Motion

    ids = spec.vehicle_ids
    i, j = ids.index("uav1"), ids.index("ugv1")
    rng = np.random.default_rng(0)
    for velocity, expected in [((0.0, 0.0, 0.0), 0.0), (None, 1.0)]:
        motion = Motion(ids, lag_s=0.0, refresh_s=1.0)
        obs = observe(spec, 0.0, rng, "uav")
        obs = {v: Observed(o.position_enu_m, o.neighbours, True, 0.0,
                           velocity if v == "uav1" else None) for v, o in obs.items()}
        motion.update(obs, 0.0)
        stale = dict(obs)  # ugv1's table is the one from t = 0
        p = obs["uav1"].position_enu_m
        stale["uav1"] = Observed((p[0] + 1.0, p[1], p[2]), obs["uav1"].neighbours, True, 0.0,
                                 velocity)
        _, slack = motion.update(stale, 0.1)
        # the jump of 1 m as the track's displacement since ugv1's table (and its speed over
        # the window, times a lag of 0: no margin)
        assert slack[j, i] == pytest.approx(expected), (velocity, slack[j, i])
    motion = Motion(ids, lag_s=0.0, refresh_s=1.0)
    obs = observe(spec, 0.0, rng, "uav")
    motion.update(obs, 0.0)
    moving = dict(obs)
    moving["uav1"] = Observed(obs["uav1"].position_enu_m, obs["uav1"].neighbours, True, 0.0,
                              (2.0, 0.0, 0.0))  # 2 m/s by its INS, its fix stuck
    _, slack = motion.update(moving, 0.5)
    assert slack[j, i] == 0.0
