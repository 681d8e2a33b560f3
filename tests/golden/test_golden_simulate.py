"""`simulate --attack all` on the case study plays the same game as the golden file records.

The golden file was written by ``tests/golden/regenerate.py``. The game is deterministic on
one machine, not across machines: other BLAS kernels and Clarabel's stopping point move
each SDP's answer within the solver's accuracy and the iterated game amplifies that, from
~1e-6 of lambda_2 at the first update to ~1e-2 after the separation becomes active. So
the comparison (``golden_compare.mismatches``) allows, per update, ten times the spread
measured under legitimate variations (tests/golden/README.md); ``attack`` is exact, and
``status`` and ``converged_at`` are exact up to the knife edges the game itself defines.

The other two tests hold the tolerance between both sides: the worst measured legitimate
variation passes, and a game changed by a tenth of a percent fails at its first update.
"""

import json
import tomllib

import pytest
from golden_compare import mismatches
from mission_variant import write_variant
from regenerate import GOLDEN, MISSION, RUNS, play

GOLD = json.loads(GOLDEN.read_text())["runs"]


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    return play(tmp_path_factory.mktemp("golden"))


@pytest.mark.parametrize("run", RUNS)
def test_same_game_as_golden(played, run):
    assert len(played[run]["lambda2"]) == len(GOLD[run]["lambda2"]) == 20
    diffs = mismatches(played, GOLD, runs=(run,))
    assert diffs == [], diffs[:10]


def test_starts_moved_by_a_nanometre_play_the_golden_game(tmp_path):
    # the seed whose spread was the largest of the three measured (README): the rounding of
    # another machine at the start, where the game has 20 updates to amplify it
    mission = write_variant(MISSION, tmp_path / "nudged.toml", nudge_m=1e-9, seed=2)
    diffs = mismatches(play(tmp_path / "out", mission), GOLD)
    assert diffs == [], diffs[:10]


def test_a_game_with_the_separation_a_tenth_of_a_percent_smaller_fails(tmp_path):
    sep = tomllib.loads(MISSION.read_text())["teams"][0]["min_separation_m"]
    mission = write_variant(MISSION, tmp_path / "closer.toml",
                            teams={"min_separation_m": sep * 0.999})
    diffs = mismatches(play(tmp_path / "out", mission), GOLD)
    # caught at the first update, where the legitimate spread is smallest, in every run
    for run in RUNS:
        assert any(d.startswith(f"{run} update 1: lambda2 ") for d in diffs), diffs[:10]
