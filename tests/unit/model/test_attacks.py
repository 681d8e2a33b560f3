"""Worst-case attack targets (section VI) against brute force."""

import networkx as nx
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
from groundstation.model.graph import laplacian


def random_graph(seed, n, density=0.6):
    rng = np.random.default_rng(seed)
    a = np.where(rng.random((n, n)) < density, rng.uniform(0.05, 1.0, (n, n)), 0.0)
    return np.triu(a, 1) + np.triu(a, 1).T


def nx_lambda2(a, cut=None):
    """lambda_2 by networkx of adjacency ``a`` without edge ``cut``."""
    g = nx.from_numpy_array(a)
    if cut is not None:
        g.remove_edge(*cut)
    return float(sorted(nx.laplacian_spectrum(g, weight="weight"))[1])


def twins(m=3, c=0.2, w=0.1):
    """Robots 0 and 1 linked by w, each linked by c to all of a unit-weight clique K_m.

    e_0 - e_1 is a Laplacian eigenvector with eigenvalue m c + 2 w (the Fiedler pair
    when that is below (m + 2) c), and m c once the twins' link is cut.
    """
    n = m + 2
    a = np.zeros((n, n))
    a[2:, 2:] = 1.0
    np.fill_diagonal(a, 0.0)
    a[0, 2:] = a[2:, 0] = a[1, 2:] = a[2:, 1] = c
    a[0, 1] = a[1, 0] = w
    return a


def barbell():
    """Two unit K_4 joined only by the bridge (3, 4)."""
    a = np.zeros((8, 8))
    a[:4, :4] = a[4:, 4:] = 1.0
    np.fill_diagonal(a, 0.0)
    a[3, 4] = a[4, 3] = 1.0
    return a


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
        assert c.exact_lambda2 == pytest.approx(nx_lambda2(a, cut=(i, j)), abs=1e-9)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(4, 8))
def test_jam_bound_is_an_upper_bound_on_connected_graphs(seed, n):
    a = random_graph(seed, n)
    assume(nx.is_connected(nx.from_numpy_array(a)))
    found = jam_candidates(a)
    for c in found:  # Courant-Fischer with the old Fiedler vector
        assert c.exact_lambda2 <= c.bound + 1e-9


def test_jam_bound_is_tight_when_the_fiedler_vector_lives_on_the_link():
    m, c, w = 3, 0.2, 0.1
    a = twins(m, c, w)
    assert nx_lambda2(a) == pytest.approx(m * c + 2 * w)
    paper = worst_case("jam", a)
    assert paper.target == (0, 1)
    assert paper.score == pytest.approx(2 * w)            # w (u_0 - u_1)^2 with u = (e_0 - e_1)/sqrt 2
    assert paper.bound == pytest.approx(m * c)
    assert paper.exact_lambda2 == pytest.approx(m * c)     # tight, and still connected
    others = [(i, j) for i in range(len(a)) for j in range(i + 1, len(a))
              if a[i, j] > 0 and (i, j) != (0, 1)]
    assert all(nx_lambda2(a, cut=e) > m * c + 1e-6 for e in others)  # nothing does worse


def test_paper_jams_the_bridge_of_a_barbell_and_that_is_truly_worst():
    a = barbell()
    paper = worst_case("jam", a)
    assert paper.target == (3, 4)
    assert paper.exact_lambda2 == pytest.approx(0.0, abs=1e-12)
    assert nx_lambda2(a) > 0.1
    assert all(nx_lambda2(a, cut=c.target) > 0.1 for c in jam_candidates(a) if c.target != (3, 4))
    assert truly_worst("jam", a).target == (3, 4)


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
