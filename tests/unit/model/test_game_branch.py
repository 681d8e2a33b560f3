"""A game continued from another game's first updates is the game replayed from the start.

Tolerance: none, bit for bit. The branched game asks the same questions as the replay (the
same positions, the prefix being the replay's own updates) of the same solver objects,
each built from the same first problem (:mod:`groundstation.model.solver_state`), and
Clarabel's answer depends on that first problem and the question alone; one process, one
BLAS. What a tolerance would have to tell apart is a solver built from another problem: it
answers 1e-6 m to 1e-4 m differently after one update (4e-6 m measured on these missions),
so anything below 1e-7 m would say the same as exact equality does.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundstation.model.attacks import AttackKind
from groundstation.model.game import planner_for, play
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.study.generate import MissionShape, generate

UPDATES = 14
#: The study's windows: transient from update 6 for 2 updates, persistent from 10 on.
WINDOWS = {"transient": (6, 2), "persistent": (10, None)}
RUNS = [(kind, mode) for kind in AttackKind for mode in WINDOWS]


def positions(result):
    return np.array([r.positions_m for r in result.updates])


def attacked(spec, kind, mode):
    start, duration = WINDOWS[mode]
    return spec.with_attacks((AttackSpec(kind, start, duration, WORST),))


@pytest.fixture(scope="module")
def games():
    """A 4+4 mission's attack-free game, every attacked game branched from it (in a row, as
    a study plays them), then each replayed from the start on a planner of its own."""
    _, mission = generate(MissionShape(uavs=4, ugvs=4, updates=UPDATES), 3, 1)
    spec = mission.game_spec()
    planner = planner_for(spec)
    base = play(spec, planner, UPDATES, with_team_optimal=False, prefixes_at={5, 9})
    prefix = {p.updates: p for p in base.prefixes}
    branched = {(k, m): play(attacked(spec, k, m), planner, UPDATES, with_team_optimal=False,
                             start=prefix[WINDOWS[m][0] - 1]) for k, m in RUNS}
    replayed = {(k, m): play(attacked(spec, k, m), planner_for(spec), UPDATES,
                             with_team_optimal=False) for k, m in RUNS}
    return spec, planner, prefix, branched, replayed


@pytest.mark.parametrize(("kind", "mode"), RUNS)
def test_a_branched_game_is_the_replayed_game_bit_for_bit(games, kind, mode):
    _, _, prefix, branched, replayed = games
    b, r = branched[kind, mode], replayed[kind, mode]
    start = WINDOWS[mode][0]
    # it did branch: its first updates are the prefix's records themselves, not played again
    assert all(u is p for u, p in zip(b.updates, prefix[start - 1].records, strict=False))
    assert len(b.updates) == len(r.updates) == UPDATES
    np.testing.assert_array_equal(positions(b), positions(r))
    assert [u.lambda2 for u in b.updates] == [u.lambda2 for u in r.updates]
    assert [u.status for u in b.updates] == [u.status for u in r.updates]
    assert b.converged_at == r.converged_at
    assert [(a.kind, a.target) for a in b.attacks] == [(a.kind, a.target) for a in r.attacks]
    assert [(u.k, u.solve_ms > 0) for u in b.updates[start - 1:] if u.team] == \
        [(u.k, u.solve_ms > 0) for u in r.updates[start - 1:] if u.team]


def test_a_prefix_whose_solvers_were_dropped_is_played_again(games):
    spec, planner, prefix, _, replayed = games
    planner.fresh()  # the prefix's solvers are gone: continuing would not be the same game
    seen = []
    again = play(attacked(spec, AttackKind.JAM, "transient"), planner, UPDATES,
                 with_team_optimal=False, start=prefix[5], on_update=seen.append)
    assert again.updates[0] is not prefix[5].records[0]
    assert [u.k for u in seen] == list(range(1, UPDATES + 1))
    np.testing.assert_array_equal(positions(again),
                                  positions(replayed[AttackKind.JAM, "transient"]))


def test_the_prefix_is_reported_to_on_update_before_the_rest(games):
    spec, planner, _, _, _ = games
    base = play(spec, planner, UPDATES, with_team_optimal=False, prefixes_at={5})
    seen = []
    play(attacked(spec, AttackKind.DOS, "transient"), planner, UPDATES,
         with_team_optimal=False, start=base.prefixes[0], on_update=seen.append)
    assert [u.k for u in seen] == list(range(1, UPDATES + 1))
    assert seen[:5] == list(base.prefixes[0].records)


def test_a_prefix_of_another_game_is_refused(games):
    spec, planner, prefix, _, _ = games
    moved = replace(spec, start_positions_enu_m=tuple(
        (x + 0.1, y, z) for x, y, z in spec.start_positions_enu_m))
    with pytest.raises(ValueError, match="not a prefix"):
        play(moved, planner, UPDATES, with_team_optimal=False, start=prefix[5])
    early = spec.with_attacks((AttackSpec(AttackKind.GPS, 3, 2, WORST),))
    with pytest.raises(ValueError, match="not a prefix"):
        play(early, planner, UPDATES, with_team_optimal=False, start=prefix[5])
    with pytest.raises(ValueError, match="longer than the game"):
        play(spec, planner, 4, with_team_optimal=False, start=prefix[5])


def test_a_planner_without_reproducible_answers_replays_the_prefix():
    _, mission = generate(MissionShape(uavs=3, ugvs=3, updates=8, method="first_order"), 3, 2)
    spec = mission.game_spec()
    planner = planner_for(spec)
    base = play(spec, planner, 8, with_team_optimal=False, prefixes_at={5})
    (prefix,) = base.prefixes
    assert prefix.solvers is None
    again = play(attacked(spec, AttackKind.DOS, "transient"), planner, 8,
                 with_team_optimal=False, start=prefix)
    assert again.updates[0] is not prefix.records[0] and len(again.updates) == 8
