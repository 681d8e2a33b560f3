"""The golden comparison's exact fields and knife edges, on hand-edited copies of the golden
runs (no game played): what another machine may change passes, what it may not fails."""

import copy
import json

from golden_compare import SPREAD_LAMBDA2_REL, mismatches
from regenerate import GOLDEN

GOLD = json.loads(GOLDEN.read_text())["runs"]


def edited(run, **fields):
    got = copy.deepcopy(GOLD)
    got[run].update(fields)
    return got


def statuses(run, k, status):
    s = list(GOLD[run]["status"])
    s[k - 1] = status
    return s


def test_the_golden_runs_match_themselves():
    assert mismatches(GOLD, GOLD) == []


def test_kept_for_shrunk_only_where_the_update_gained_less_than_the_game_tolerance():
    # none, update 19: shrunk with a rise of 6e-6 (measured: kept under tighter solver
    # tolerances); update 13: moved with a rise of 9%, which no machine keeps
    assert GOLD["none"]["status"][18] == "shrunk" and GOLD["none"]["status"][12] == "moved"
    assert mismatches(edited("none", status=statuses("none", 19, "kept")), GOLD) == []
    assert mismatches(edited("none", status=statuses("none", 13, "kept")), GOLD) == [
        "none update 13: status 'kept' != 'moved'"]
    # moved against shrunk (a full step against a halved one): exact while lambda_2's
    # spread is under the game's tolerance (through update 10), open from update 11
    assert GOLD["none"]["status"][8] == "moved"
    assert SPREAD_LAMBDA2_REL[9] < 1e-3 <= SPREAD_LAMBDA2_REL[10]
    assert mismatches(edited("none", status=statuses("none", 9, "shrunk")), GOLD) == [
        "none update 9: status 'shrunk' != 'moved'"]
    assert mismatches(edited("none", status=statuses("none", 19, "moved")), GOLD) == []


def test_an_attack_on_another_target_fails():
    attack = copy.deepcopy(GOLD["gps"]["attack"])
    attack[5] = {"kind": "gps", "target": "uav4"}
    assert mismatches(edited("gps", attack=attack), GOLD) == [
        f"gps update 6: attack {attack[5]!r} != {GOLD['gps']['attack'][5]!r}"]


def test_dos_may_converge_where_its_knife_edge_allows_and_must_follow_its_own_series():
    # dos, update 19 gains 1.00006e-3 against the threshold 1e-3: a lambda_2 lower by far
    # less than the tolerance makes updates 18 and 19 a flat round (measured on other BLAS)
    lam = list(GOLD["dos"]["lambda2"])
    before = list(GOLD["dos"]["lambda2_before"])
    lam[18] -= 1e-6
    before[19] = lam[18]
    assert 1e-6 < SPREAD_LAMBDA2_REL[18] * lam[18]
    flat = dict(lambda2=lam, lambda2_before=before)
    assert mismatches(edited("dos", **flat, converged_at=17), GOLD) == []
    # the same series recorded without its equilibrium: the rule disagrees
    assert mismatches(edited("dos", **flat), GOLD) == [
        "dos: converged_at None, the rule on its own series gives 17"]


def test_an_equilibrium_no_series_within_the_tolerance_reaches_fails():
    # none, flattened after update 4: far outside lambda_2's tolerance, and no series within
    # it converges at 4 (updates 5 and 6 gain 100% and 62%)
    lam = list(GOLD["none"]["lambda2"][:4]) + [GOLD["none"]["lambda2"][3]] * 16
    got = edited("none", lambda2=lam, lambda2_before=[GOLD["none"]["lambda2_before"][0], *lam[:-1]],
                 converged_at=4)
    assert "none: converged_at 4 != 17, and no series within the lambda2 tolerance converges " \
           "there" in mismatches(got, GOLD)
