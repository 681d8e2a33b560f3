"""An independent lambda_2 from positions: the link law written out by hand, networkx's spectrum."""

import math

import networkx as nx
import numpy as np
import pytest


def reference_lambda2(positions_m, team_index, links, cut_links=(), removed=()):
    """lambda_2 of the network as the paper defines it, without the code under test."""
    x = np.asarray(positions_m, dtype=float)
    gone = set(int(r) for r in removed)
    cut = {frozenset((int(i), int(j))) for i, j in cut_links}
    g = nx.Graph()
    g.add_nodes_from(i for i in range(len(x)) if i not in gone)
    for i in g.nodes:
        for j in g.nodes:
            if j <= i or frozenset((i, j)) in cut:
                continue
            p = links.same_team if team_index[i] == team_index[j] else links.cross_team
            d = math.dist(x[i], x[j])
            if d < p.rho1_m:
                w = 1.0
            elif d <= p.rho2_m:
                w = math.exp(-p.alpha * (d - p.rho1_m) / (p.rho2_m - p.rho1_m))
            else:
                continue
            g.add_edge(i, j, weight=w)
    if g.number_of_nodes() < 2:
        return 0.0
    return max(float(sorted(nx.laplacian_spectrum(g, weight="weight"))[1]), 0.0)


@pytest.fixture(scope="session")
def lambda2_of():
    return reference_lambda2
