"""What a planner detects in its telemetry: the detectors on observed networks, which table
speaks for which pair (Settling), and raise-once, clear-once confirmation (Confirmer)."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.believed import Observed, assemble
from groundstation.mission import load_mission
from groundstation.model.links import weight_matrix
from groundstation.planner.alerts import Finding
from groundstation.planner.defence import (
    CLEAR_S,
    CONFIRM_S,
    Confirmer,
    Motion,
    Watch,
    defend,
    detect_attacks,
    quality_matrix,
    scan,
)
from groundstation.protocol.vocab import AlertKind

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def mission():
    return load_mission(ROOT / "missions" / "paper_case_study.toml").game_spec()


def everyone_hears_everyone(mission, x=None, rng=None):
    """Every vehicle's table: the link law at positions ``x`` (default the start), plus noise."""
    ids = mission.vehicle_ids
    x = mission.start_m if x is None else x
    w = weight_matrix(x, mission.team_array, mission.links)
    if rng is not None:
        w = np.where(w > 0, np.clip(w + rng.normal(0, 0.02, w.shape), 1e-3, 1.0), 0.0)
    return {v: Observed(tuple(x[i]), {ids[j]: float(w[i, j]) for j in range(len(ids))
                                      if w[i, j] > 0 and j != i}, True)
            for i, v in enumerate(ids)}


def test_an_honest_case_study_is_not_flagged_and_defend_changes_nothing(mission):
    obs = everyone_hears_everyone(mission)
    assert scan(mission, obs, None, detect_attacks, 0.02).findings == []
    plain, defended = assemble(mission, obs), defend(mission, obs, [])
    assert defended.faults == plain.faults and defended.faults.frozen == ()
    assert np.array_equal(defended.positions_m, plain.positions_m)


def test_one_lying_fix_is_flagged_alone_and_re_estimated_from_its_ranges(mission):
    obs = everyone_hears_everyone(mission)  # radios from the start positions (the truth)
    truth = obs["uav3"].position_enu_m
    lie = (truth[0] + 1.0, truth[1], truth[2])
    obs["uav3"] = Observed(lie, obs["uav3"].neighbours, True)
    q = quality_matrix(mission, obs)
    ids = mission.vehicle_ids
    assert q[ids.index("uav3"), ids.index("uav2")] == obs["uav3"].neighbours["uav2"]
    found = scan(mission, obs, None, detect_attacks, 0.02).findings
    assert [(f.kind, f.targets) for f in found] == [(AlertKind.SPOOFING, ("uav3",))]
    assert np.linalg.norm(np.subtract(found[0].estimate_enu_m, truth)) < 0.1
    view = defend(mission, obs, found)
    i = ids.index("uav3")
    assert view.faults.frozen == (i,) and np.linalg.norm(view.positions_m[i] - truth) < 0.1


def test_defend_removes_the_flooded_and_cuts_the_jammed(mission):
    obs = everyone_hears_everyone(mission)
    ids = mission.vehicle_ids
    view = defend(mission, obs, [Finding(AlertKind.FLOODING, ("ugv2",)),
                                 Finding(AlertKind.JAMMING, ("ugv1", "uav1"))])
    assert ids.index("ugv2") in view.faults.removed
    assert tuple(sorted((ids.index("uav1"), ids.index("ugv1")))) in view.faults.cut_links



def test_a_pair_gets_the_slack_its_ends_moved_and_a_noisy_table_that_stops_changing_is_out(
        mission):
    ids = mission.vehicle_ids
    n = len(ids)
    i, j, k = ids.index("uav1"), ids.index("uav2"), ids.index("ugv1")
    lag_s = 0.5
    motion = Motion(ids, lag_s=lag_s, refresh_s=1.0)
    obs = everyone_hears_everyone(mission, rng=np.random.default_rng(1))
    known, slack = motion.update(obs, 0.0)
    assert known.sum() == n * (n - 1) and not slack.any()  # fresh tables, nothing moved
    old_table = obs["uav2"]
    p = obs["uav1"].position_enu_m
    moved = (p[0] + 0.3, p[1] + 0.4, p[2])  # 0.5 m in 0.2 s, reported 0.3 s late
    obs = everyone_hears_everyone(mission, rng=np.random.default_rng(2))
    obs["uav1"] = Observed(moved, obs["uav1"].neighbours, True, age_s=0.3)
    obs["uav2"] = old_table  # uav2's table is still the one from t = 0
    known, slack = motion.update(obs, 0.2)
    # uav1's speed over the last 0.5 s is 1 m/s: it may be 1 m/s x (0.3 + lag) from its report
    margin = 1.0 * (0.3 + lag_s)
    assert slack[j, i] == pytest.approx(0.5 + margin)  # uav2's old table: also the 0.5 m moved
    assert slack[k, i] == pytest.approx(margin)  # a table taken after the move
    assert slack[i, j] == pytest.approx(margin)
    assert slack[j, k] == 0.0 and slack[k, j] == 0.0  # neither end moved
    obs = everyone_hears_everyone(mission, rng=np.random.default_rng(3))
    obs["uav1"] = Observed(moved, obs["uav1"].neighbours, True)
    known, slack = motion.update(obs, 0.8)  # uav1 still for 0.6 s, new tables everywhere
    assert not slack.any() and known.sum() == n * (n - 1)
    frozen = obs["uav2"]  # its datagrams are lost from now on
    for t in (1.4, 2.0):
        obs = everyone_hears_everyone(mission, rng=np.random.default_rng(int(t * 10)))
        obs["uav1"] = Observed(moved, obs["uav1"].neighbours, True)
        obs["uav2"] = frozen
        known, _ = motion.update(obs, t)
    assert not known[j].any() and known[i].sum() == n - 1  # 1.2 s unchanged: no evidence
    quiet = Motion(ids, lag_s=lag_s, refresh_s=1.0, noisy=False)  # exact radios: unchanged is fine
    for t in (0.0, 5.0):
        known, _ = quiet.update(obs, t)
    assert known.sum() == n * (n - 1)


def test_a_lie_in_one_scan_is_no_alert_and_a_lasting_one_is_raised_once_and_cleared_once():
    lie = Finding(AlertKind.SPOOFING, ("uav3",), {"residual_m": 1.0})
    book = Confirmer()
    always = lambda f: True  # noqa: E731
    never = lambda f: False  # noqa: E731
    assert book.update([lie], 0.0, 1, always) == ([], [])
    assert book.update([], 0.5, 1, always) == ([], [])  # gone at once: a race, not an attack
    assert book.update([], 0.6, 1, always) == ([], [])  # more misses than hits: dropped
    assert book.pending == {}
    # a race at a move's start: two hits, the move is seen (no judgement), then at rest misses
    for t in (1.0, 1.1):
        assert book.update([lie], t, 1, always) == ([], [])
    for t in np.arange(1.2, 4.0, 0.1):
        assert book.update([], t, 1, never) == ([], [])
    assert book.update([lie], 4.05, 1, always) == ([], [])  # late hit: over clear_s, afresh
    assert book.update([], 4.1, 1, always) == ([], [])
    assert book.update([], 4.2, 1, always) == ([], [])
    assert book.pending == {}
    # a lasting lie, missed once by the noise and not judged for a while
    assert book.update([lie], 5.0, 1, always) == ([], [])
    assert book.update([], 5.0 + CONFIRM_S / 4, 1, always) == ([], [])  # one miss: noise
    assert book.update([lie], 5.0 + CONFIRM_S / 3, 1, always) == ([], [])
    assert book.update([], 5.0 + CONFIRM_S / 2, 1, never) == ([], [])  # neither hit nor miss
    assert book.update([lie], 5.0 + 2 * CONFIRM_S / 3, 1, always) == ([], [])  # 3 hits: short
    raised, cleared = book.update([lie], 5.0 + CONFIRM_S, 2, always)
    assert raised == [lie] and cleared == [] and book.since[lie.key] == 2
    t = 5.0 + CONFIRM_S
    assert book.update([lie], t + 0.5, 3, always) == ([], [])  # seen again: not re-raised
    # scans that cannot judge it (its neighbours moving) neither clear nor prolong it
    for dt in np.arange(1.0, 3 * CLEAR_S, 0.5):
        assert book.update([], t + dt, 3, lambda f: False) == ([], [])
    t += 3 * CLEAR_S
    assert book.update([], t, 4, always) == ([], [])
    assert book.update([], t + CLEAR_S / 2, 4, always) == ([], [])
    assert book.update([], t + CLEAR_S, 5, always) == ([], [lie])
    assert book.active == {}


def test_the_watch_raises_a_lasting_spoof_and_nothing_for_honest_noisy_scans(mission):
    ids = mission.vehicle_ids
    watch = Watch(mission, detect_attacks, 0.02)
    rng = np.random.default_rng(5)
    for step in range(12):  # honest, at rest, fresh noise each scan: nothing, ever
        raised, cleared = watch.scan(everyone_hears_everyone(mission, rng=rng), 0.5 * step, 1)
        assert raised == [] and cleared == []
    truth = mission.start_m
    liar = ids.index("uav3")
    t, got = 6.0, []
    for _ in range(8):
        t += 0.5
        obs = everyone_hears_everyone(mission, truth, rng)
        p = truth[liar]
        obs["uav3"] = Observed((p[0] + 1.0, p[1], p[2]), obs["uav3"].neighbours, True)
        got += watch.scan(obs, t, 2)[0]
    assert [(f.kind, f.targets) for f in got] == [(AlertKind.SPOOFING, ("uav3",))]
    assert [f.key for f in watch.active] == [got[0].key]


