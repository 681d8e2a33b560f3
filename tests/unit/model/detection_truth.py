"""The detectors' truth, written out without the code under test: the link law by hand,
neighbour tables drawn as ``clip(w + N(0, noise), 0, 1)`` with links beyond rho2 unheard
(as the simulators measure them), random fields of 6 UAVs over 6 UGVs."""

import math

import numpy as np

from groundstation.model.links import LinkModel, LinkParams

SAME = LinkParams(1.0, 3.0, 5.0)  # missions/paper_case_study.toml
CROSS = LinkParams(1.5, 5.0, 4.0)
LINKS = LinkModel(SAME, CROSS)
NOISE = 0.02
GNSS_M = 0.02
TEAMS = np.array([0] * 6 + [1] * 6)
EXAMPLES = 200  # valid examples per hypothesis test; each a whole 12-robot network


def law(d, p):
    if d < p.rho1_m:
        return 1.0
    if d <= p.rho2_m:
        return math.exp(-p.alpha * (d - p.rho1_m) / (p.rho2_m - p.rho1_m))
    return 0.0


def true_weights(x, teams):
    n = len(x)
    w = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                w[i, j] = law(math.dist(x[i], x[j]), SAME if teams[i] == teams[j] else CROSS)
    return w


def neighbour_tables(w, rng, noise=NOISE):
    q = np.clip(w + rng.normal(0.0, noise, w.shape), 0.0, 1.0)
    q[w == 0.0] = 0.0
    np.fill_diagonal(q, 0.0)
    return q


def connected(w):
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in np.nonzero(w[i] > 0)[0]:
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    return len(seen) == len(w)


def field(seed):
    """6 UAVs (z 2-4 m) over 6 UGVs (z 0), each placed near an earlier robot, 0.6325 m apart."""
    rng = np.random.default_rng(seed)
    x = [np.array([0.0, 0.0, 3.0])]
    while len(x) < 12:
        uav = len(x) < 6
        base = x[rng.integers(len(x))]
        p = base + rng.uniform(-2.5, 2.5, 3)
        p[2] = rng.uniform(2.0, 4.0) if uav else 0.0
        if all(math.dist(p, o) >= 0.6325 for o in x):
            x.append(p)
    x = np.array(x)
    w = true_weights(x, TEAMS)
    return x, w, rng
