"""The game on the paper's case study: monotone, converges, attacks applied as modelled."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import AttackConfig, load_mission
from groundstation.model.game import (
    converged_at,
    planner_for,
    play,
    playing_team,
    round_slots,
)
from groundstation.model.planning import true_lambda2

ROOT = Path(__file__).resolve().parents[3]
CASE = ROOT / "missions" / "paper_case_study.toml"


@pytest.fixture(scope="module")
def mission():
    return load_mission(CASE)


@pytest.fixture(scope="module")
def planner(mission):
    return planner_for(mission)


@pytest.fixture(scope="module")
def baseline(mission, planner):
    return play(mission, planner)


def test_alternating_schedule(mission):
    assert [mission.teams[playing_team(mission, k)].name for k in range(1, 5)] == \
        ["uav", "ugv", "uav", "ugv"]
    assert round_slots(mission) == 2


def test_case_study_is_monotone_and_converges_within_20_updates(baseline, mission):
    lam = np.concatenate([[baseline.initial_lambda2], baseline.lambda2])
    assert np.all(np.diff(lam) >= -1e-12)
    assert baseline.converged_at is not None and baseline.converged_at <= 20
    assert lam[-1] > 100 * lam[0]
    # recorded lambda2 is the truth of the recorded positions
    for u in baseline.updates:
        assert u.lambda2 == pytest.approx(true_lambda2(u.positions_m, mission.team_index,
                                                       mission.links))


def test_equilibrium_is_close_to_the_team_optimum(baseline):
    assert baseline.team_optimal_lambda2 is not None
    assert baseline.lambda2[-1] <= baseline.team_optimal_lambda2 + 1e-9
    assert baseline.lambda2[-1] >= 0.8 * baseline.team_optimal_lambda2


def test_each_team_moves_only_its_own_robots(baseline, mission):
    prev = baseline.initial_positions_m
    for u in baseline.updates:
        still = mission.team_index != [t.name for t in mission.teams].index(u.team)
        np.testing.assert_array_equal(u.positions_m[still], prev[still])
        prev = u.positions_m


def test_converged_at_needs_a_whole_round_without_gain(baseline):
    recs = list(baseline.updates)
    k = converged_at(recs, 2, 1e-3)
    assert k == baseline.converged_at
    assert converged_at(recs[:3], 2, 1e-3) is None  # early updates all improve


@pytest.mark.parametrize("kind", ["gps", "jam", "dos"])
def test_worst_case_attack_is_applied_for_its_duration(mission, planner, kind):
    m = mission.with_attacks((AttackConfig(kind, 6, 2, "worst"),))
    result = play(m, planner, updates=9, with_team_optimal=False)
    (attack,) = result.attacks
    best = max(attack.candidates, key=lambda c: c.score)
    assert attack.target == best.target and attack.chosen == "worst"
    for u in result.updates:
        assert (len(u.attacks) == 1) == (6 <= u.k <= 7)
    during = result.updates[5]
    before = result.updates[4].positions_m
    if kind == "gps":
        np.testing.assert_array_equal(during.positions_m[attack.target], before[attack.target])
    elif kind == "jam":
        assert during.lambda2 == pytest.approx(true_lambda2(
            during.positions_m, m.team_index, m.links, cut_links=[attack.target]))
    else:
        assert during.lambda2 == pytest.approx(true_lambda2(
            during.positions_m, m.team_index, m.links, removed=[attack.target]))


def test_named_jam_target_and_persistent_attack(mission, planner):
    m = mission.with_attacks((AttackConfig("jam", 3, None, ("uav1", "ugv1")),))
    result = play(m, planner, updates=6, with_team_optimal=False)
    assert result.attacks[0].target == (0, 6) and result.attacks[0].chosen == "named"
    assert all(len(u.attacks) == 1 for u in result.updates[2:])
