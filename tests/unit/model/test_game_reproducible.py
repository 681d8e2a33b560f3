"""A game's outcome depends on its inputs alone: not on the games its planner played before,
and not on whether answers to repeated questions are reused."""

from pathlib import Path

import numpy as np

from groundstation.mission import load_mission
from groundstation.model.game import planner_for, play
from groundstation.model.planning import Planner

ROOT = Path(__file__).resolve().parents[3]
CASE = load_mission(ROOT / "missions" / "paper_case_study.toml")


def positions(result):
    return np.array([r.positions_m for r in result.updates])


def test_a_planner_that_played_other_games_plays_this_one_as_a_fresh_one():
    spec = CASE.game_spec()
    fresh = play(spec, planner_for(spec), 12, with_team_optimal=False)
    used = planner_for(spec)
    play(spec, used, 7, with_team_optimal=False)  # other games first: another history
    play(spec, used, 12, with_team_optimal=False)
    again = play(spec, used, 12, with_team_optimal=False)
    # exact: one process, one BLAS; across machines the game is not (tests/golden/README.md)
    np.testing.assert_array_equal(positions(again), positions(fresh))
    assert [r.lambda2 for r in again.updates] == [r.lambda2 for r in fresh.updates]


def test_reusing_answers_at_a_fixed_point_changes_nothing(monkeypatch):
    spec = CASE.game_spec()
    reused = play(spec, planner_for(spec), 30, with_team_optimal=False)
    monkeypatch.setattr(Planner, "deterministic", False)
    asked = play(spec, planner_for(spec), 30, with_team_optimal=False)
    # exact: the same questions in the same process get the same answers, bit for bit
    np.testing.assert_array_equal(positions(reused), positions(asked))
    assert [r.status for r in reused.updates] == [r.status for r in asked.updates]
    # the case study reaches a fixed point: its last rounds repeat and cost nothing
    free = [r.k for r in reused.updates if r.team is not None and r.solve_ms == 0.0]
    assert free and all(r.solve_ms > 0.0 for r in asked.updates if r.team is not None)
    assert all(reused.updates[k - 1].status == "kept" for k in free)
