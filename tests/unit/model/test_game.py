"""The game on the paper's case study: monotone, converges, attacks applied as modelled."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.model.attacks import AttackKind
from groundstation.model.game import planner_for, play
from groundstation.model.metrics import converged_at
from groundstation.model.schedule import AttackSpec, TeamSchedule, playing_team, round_slots
from groundstation.model.vocab import UpdateStatus

ROOT = Path(__file__).resolve().parents[3]
CASE = ROOT / "missions" / "paper_case_study.toml"


@pytest.fixture(scope="module")
def spec():
    return load_mission(CASE).game_spec()


@pytest.fixture(scope="module")
def planner(spec):
    return planner_for(spec)


@pytest.fixture(scope="module")
def baseline(spec, planner):
    return play(spec, planner)


def after(start, series):
    return [start, *series[:-1]], list(series)


def test_converged_at_on_hand_made_series():
    # gains at updates 1, 2; updates 3 and 4 flat: the round after update 2 brings nothing
    assert converged_at(*after(0.1, [0.2, 0.4, 0.4, 0.4]), 2, 1e-3) == 2
    # still gaining at update 4: no flat round yet
    assert converged_at(*after(0.1, [0.2, 0.4, 0.5, 0.6]), 2, 1e-3) is None
    # flat from the start: the start was the equilibrium
    assert converged_at(*after(1.0, [1.0, 1.0, 1.0, 1.0]), 2, 1e-3) == 0
    # a gain of 0.05% is below a 0.1% tolerance but above a 0.01% one
    series = [2.0, 2.001, 2.002, 2.003]
    assert converged_at(*after(1.0, series), 2, 1e-3) == 1
    assert converged_at(*after(1.0, series), 2, 1e-4) is None
    # a flat round only counts when it is whole: three-slot rounds need three flat slots
    # (gains at updates 1 and 4: two flat slots between them make a round of 2, not of 3)
    assert converged_at(*after(0.1, [0.5, 0.5, 0.5, 0.9, 0.9]), 2, 1e-3) == 1
    assert converged_at(*after(0.1, [0.5, 0.5, 0.5, 0.9, 0.9]), 3, 1e-3) is None
    assert converged_at(*after(0.1, [0.5, 0.9, 0.9, 0.9, 0.9]), 3, 1e-3) == 2
    # drops are no gain
    assert converged_at(*after(1.0, [2.0, 1.5, 1.0]), 2, 1e-3) == 1


def test_converged_at_counts_connecting_updates_as_gains():
    before, series = after(0.0, [0.0, 0.0, 0.0, 0.0])
    assert converged_at(before, series, 2, 1e-3) == 0
    assert converged_at(before, series, 2, 1e-3, connecting=[True, True, False, False]) == 2
    assert converged_at(before, series, 2, 1e-3, connecting=[True, False, True, False]) is None
    # below 1e-9 a rise from 0 counts relative to 1e-9
    assert converged_at([0.0, 1e-6, 1e-6], [1e-6, 1e-6, 1e-6], 1, 1e-3) == 1


def test_converged_at_refuses_mismatched_series():
    with pytest.raises(ValueError, match="differ in length"):
        converged_at([1.0], [1.0, 2.0], 2, 1e-3)


def test_schedules_alternate_and_a_round_is_the_lcm_of_the_periods(spec):
    assert [spec.team_names[spec.playing_team(k)] for k in range(1, 5)] == ["uav", "ugv", "uav", "ugv"]
    assert spec.round_slots == 2
    three = (TeamSchedule(3, 0), TeamSchedule(2, 1))
    assert round_slots(three) == 6
    assert [playing_team(three, k) for k in range(1, 7)] == [0, 1, None, 0, None, 1]


def test_case_study_is_monotone_and_converges(baseline, spec, lambda2_of):
    lam = np.concatenate([[baseline.initial_lambda2], baseline.lambda2])
    assert np.all(np.diff(lam) >= -1e-12)
    # README: equilibrium at update 17 of 20 (a flat round needs two slots after it)
    # exact: 17 under every legitimate variation of tests/golden/README.md; its rounds are
    # >= 5x the measured spread of the rises away from the 1e-3 threshold
    assert baseline.converged_at == 17
    assert lam[-1] > 100 * lam[0]
    # recorded lambda2 is the truth of the recorded positions (independent reference)
    for u in baseline.updates[::4]:
        assert u.lambda2 == pytest.approx(lambda2_of(u.positions_m, spec.team_index, spec.links),
                                          rel=1e-9, abs=1e-9)


def test_equilibrium_is_close_to_the_team_optimum(baseline):
    # README: the equilibrium is 99.6% of the team optimum (5.725)
    # abs 5e-3: the README's rounding; BLAS kernels and nudged starts move it by <= 4e-5
    assert baseline.team_optimal_lambda2 == pytest.approx(5.725, abs=5e-3)
    assert baseline.lambda2[-1] >= 0.99 * baseline.team_optimal_lambda2


def test_each_team_moves_only_its_own_robots(baseline, spec):
    prev = baseline.initial_positions_m
    for u in baseline.updates:
        still = spec.team_array != spec.team_names.index(u.team)
        np.testing.assert_array_equal(u.positions_m[still], prev[still])
        assert np.any(u.positions_m != prev) or u.status in (UpdateStatus.KEPT, UpdateStatus.FROZEN)
        prev = u.positions_m


@pytest.mark.parametrize("kind", list(AttackKind))
def test_worst_case_attack_is_applied_for_its_duration(spec, planner, kind, lambda2_of):
    game = spec.with_attacks((AttackSpec(kind, 6, 2),))
    result = play(game, planner, updates=9, with_team_optimal=False)
    (attack,) = result.attacks
    best = max(attack.candidates, key=lambda c: c.score)
    assert attack.target == best.target and attack.chosen == "worst"
    for u in result.updates:
        assert (len(u.attacks) == 1) == (6 <= u.k <= 7)
    during = result.updates[5]
    before = result.updates[4].positions_m
    teams, links = spec.team_index, spec.links
    if kind is AttackKind.GPS:
        np.testing.assert_array_equal(during.positions_m[attack.target], before[attack.target])
        expected = lambda2_of(during.positions_m, teams, links)
    elif kind is AttackKind.JAM:
        expected = lambda2_of(during.positions_m, teams, links, cut_links=[attack.target])
        assert expected < lambda2_of(during.positions_m, teams, links)
    else:
        expected = lambda2_of(during.positions_m, teams, links, removed=[attack.target])
    assert during.lambda2 == pytest.approx(expected, rel=1e-9, abs=1e-9)
    after_attack = result.updates[7]  # update 8: attack over, the full network counts again
    assert after_attack.lambda2 == pytest.approx(lambda2_of(after_attack.positions_m, teams, links),
                                                 rel=1e-9, abs=1e-9)


def test_named_jam_target_and_persistent_attack(spec, planner):
    uav1, ugv1 = spec.vehicle_ids.index("uav1"), spec.vehicle_ids.index("ugv1")
    game = spec.with_attacks((AttackSpec(AttackKind.JAM, 3, None, (uav1, ugv1)),))
    result = play(game, planner, updates=6, with_team_optimal=False)
    assert result.attacks[0].target == (0, 6) and result.attacks[0].chosen == "named"
    assert [len(u.attacks) for u in result.updates] == [0, 0, 1, 1, 1, 1]


def test_attack_spec_refuses_bad_targets():
    with pytest.raises(ValueError, match="two vehicle indices"):
        AttackSpec(AttackKind.JAM, 3, None, 2)
    with pytest.raises(ValueError, match="a vehicle index"):
        AttackSpec(AttackKind.DOS, 3, None, (1, 2))
    with pytest.raises(ValueError):
        AttackSpec("emp", 3)
    assert [AttackSpec(AttackKind.GPS, 3, 2).active_at(k) for k in range(1, 7)] == \
        [False, False, True, True, False, False]
