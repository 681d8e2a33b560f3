"""Worst-case attack targets (section VI) against brute force."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from groundstation.model.attacks import (
    candidates,
    dos_candidates,
    gps_candidates,
    jam_candidates,
    truly_worst,
    worst_case,
)
from groundstation.model.graph import laplacian, network_lambda2


def random_graph(seed, n, density=0.6):
    rng = np.random.default_rng(seed)
    a = np.where(rng.random((n, n)) < density, rng.uniform(0.05, 1.0, (n, n)), 0.0)
    return np.triu(a, 1) + np.triu(a, 1).T


def test_gps_victim_has_the_largest_weighted_degree():
    a = random_graph(3, 7)
    c = worst_case("gps", a)
    assert c.target == int(np.argmax(a.sum(axis=1)))
    assert c.exact_lambda2 == pytest.approx(np.linalg.eigvalsh(laplacian(a))[1])


def test_jam_score_is_w_times_fiedler_gap():
    a = random_graph(4, 6, 0.9)
    lam, u = np.linalg.eigh(laplacian(a))
    u = u[:, 1]
    for c in jam_candidates(a):
        i, j = c.target
        assert c.score == pytest.approx(a[i, j] * (u[i] - u[j]) ** 2)
        assert c.exact_lambda2 == pytest.approx(network_lambda2(a, cut_links=[(i, j)]))


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(4, 8))
def test_jam_bound_holds_and_is_worst_case_when_tight(seed, n):
    a = random_graph(seed, n)
    found = jam_candidates(a)
    assume(found)
    for c in found:  # Courant-Fischer: the paper's value is an upper bound
        assert c.exact_lambda2 <= c.bound + 1e-9
    paper = worst_case("jam", a)
    if abs(paper.exact_lambda2 - paper.bound) < 1e-9:
        # tight bound at the paper's choice => nothing can do worse
        assert paper.exact_lambda2 == pytest.approx(truly_worst("jam", a).exact_lambda2, abs=1e-9)


def test_tight_case_exists_on_a_tree():
    # cutting any tree edge disconnects: exact 0 everywhere, the paper's bound is tight at its argmax
    a = np.zeros((4, 4))
    for i, j, w in [(0, 1, 1.0), (1, 2, 0.2), (2, 3, 1.0)]:
        a[i, j] = a[j, i] = w
    paper = worst_case("jam", a)
    assert truly_worst("jam", a).exact_lambda2 == pytest.approx(0.0, abs=1e-12)
    assert paper.exact_lambda2 == pytest.approx(0.0, abs=1e-12)


def test_dos_exact_is_lambda2_of_the_remaining_robots():
    a = random_graph(5, 6, 0.9)
    for c in dos_candidates(a):
        keep = [k for k in range(6) if k != c.target]
        expected = np.linalg.eigvalsh(laplacian(a[np.ix_(keep, keep)]))[1]
        assert c.exact_lambda2 == pytest.approx(expected)


def test_dos_on_a_star_centre_disconnects():
    a = np.zeros((5, 5))
    a[0, 1:] = a[1:, 0] = 1.0
    c = truly_worst("dos", a)
    assert c.target == 0 and c.exact_lambda2 == pytest.approx(0.0, abs=1e-12)
    assert len(gps_candidates(a)) == 5


def test_unknown_kind_and_empty_network_are_clear_errors():
    with pytest.raises(ValueError, match="unknown attack kind"):
        candidates("emp", np.zeros((3, 3)))
    with pytest.raises(ValueError, match="no jam target"):
        worst_case("jam", np.zeros((3, 3)))
