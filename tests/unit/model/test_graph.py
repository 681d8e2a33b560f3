"""Laplacian, lambda_2 and Fiedler vector: exact values, networkx, properties."""

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from groundstation.model.graph import apply_faults, block_laplacian, fiedler, lambda2, laplacian


def path(n):
    a = np.zeros((n, n))
    for i in range(n - 1):
        a[i, i + 1] = a[i + 1, i] = 1.0
    return a


def cycle(n):
    c = path(n)
    c[0, n - 1] = c[n - 1, 0] = 1.0
    return c


def complete(n):
    return np.ones((n, n)) - np.eye(n)


@pytest.mark.parametrize("n", [2, 3, 5, 8, 13])
def test_lambda2_of_path_cycle_and_complete_graphs(n):
    assert lambda2(path(n)) == pytest.approx(2 - 2 * np.cos(np.pi / n))
    if n >= 3:
        assert lambda2(cycle(n)) == pytest.approx(2 - 2 * np.cos(2 * np.pi / n))
    assert lambda2(complete(n)) == pytest.approx(n)


def test_disconnected_graph_has_zero_lambda2():
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 0] = 1.0
    a[2, 3] = a[3, 2] = 1.0
    assert lambda2(a) == pytest.approx(0.0, abs=1e-12)
    assert lambda2(np.zeros((1, 1))) == 0.0


def test_fiedler_vector_is_unit_orthogonal_to_ones_and_an_eigenvector():
    rng = np.random.default_rng(1)
    w = rng.uniform(0, 1, (7, 7))
    w = np.triu(w, 1) + np.triu(w, 1).T
    lap = laplacian(w)
    lam, u = fiedler(lap)
    assert np.linalg.norm(u) == pytest.approx(1.0)
    assert abs(u.sum()) < 1e-9
    np.testing.assert_allclose(lap @ u, lam * u, atol=1e-9)


def test_block_form_equals_direct_laplacian():
    rng = np.random.default_rng(2)
    n1, n2 = 4, 5
    a = rng.uniform(0, 1, (n1 + n2, n1 + n2))
    a = np.triu(a, 1) + np.triu(a, 1).T
    direct = laplacian(a)
    block = block_laplacian(a[:n1, :n1], a[n1:, n1:], a[:n1, n1:])
    np.testing.assert_allclose(block, direct)


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 9), st.integers(0, 2**31 - 1), st.floats(0.2, 0.9))
def test_lambda2_matches_networkx_on_random_weighted_graphs(n, seed, density):
    rng = np.random.default_rng(seed)
    g = nx.Graph()
    g.add_nodes_from(range(n))
    a = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < density:
                w = float(rng.uniform(0.05, 1.0))
                g.add_edge(i, j, weight=w)
                a[i, j] = a[j, i] = w
    expected = nx.algebraic_connectivity(g, weight="weight", method="lanczos") \
        if nx.is_connected(g) else 0.0
    assert lambda2(a) == pytest.approx(expected, abs=1e-6)


weights = arrays(np.float64, (6, 6), elements=st.floats(0.0, 1.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(weights)
def test_laplacian_is_psd_with_zero_row_sums(raw):
    a = np.triu(raw, 1) + np.triu(raw, 1).T
    lap = laplacian(a)
    np.testing.assert_allclose(lap.sum(axis=1), 0.0, atol=1e-12)
    assert np.linalg.eigvalsh(lap).min() >= -1e-10


def test_cut_links_and_removed_nodes():
    a = path(4)
    assert lambda2(a, cut_links=[(1, 2)]) == pytest.approx(0.0, abs=1e-12)
    sub, keep = apply_faults(a, removed=[0])
    assert list(keep) == [1, 2, 3]
    assert lambda2(a, removed=[0]) == pytest.approx(2 - 2 * np.cos(np.pi / 3))  # P_3 remains
    # cutting one link of the cycle C_6 leaves the path P_6
    assert lambda2(cycle(6), cut_links=[(2, 3)]) == pytest.approx(2 - 2 * np.cos(np.pi / 6))
    # a removed node is gone, not isolated: lambda2 is that of the rest (K_4), not 0
    assert lambda2(complete(5), removed=[2]) == pytest.approx(4.0)
    assert lambda2(complete(5), removed=[0, 1, 2, 3]) == 0.0
