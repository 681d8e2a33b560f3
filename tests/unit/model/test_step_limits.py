"""The step limits' projection and pair look-ups, checked by brute force with numpy."""

import numpy as np
import pytest

from groundstation.model.links import LinkModel, LinkParams, pair_law, weight, weight_derivative
from groundstation.model.sparse_graph import pairs_within, sparse_links
from groundstation.model.spec import Limits
from groundstation.model.step_limits import StepLimits

SEP = 0.6325
LIMITS = Limits((SEP, SEP), ((2.0, 4.0), (0.0, 0.0)), 1.0)
LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))


def layout(rng, per_team, spacing):
    """Two jittered grids, ``spacing`` m apart (below ~0.9 m the teams are packed: many
    pairs at their separation), UAVs in their band, UGVs on the ground."""
    cols = int(np.ceil(np.sqrt(per_team)))
    k = np.arange(per_team)
    grid = np.column_stack([spacing * (k % cols), spacing * (k // cols)])
    uav = np.column_stack([grid, rng.uniform(2.0, 4.0, per_team)])
    ugv = np.column_stack([grid + spacing / 2, np.zeros(per_team)])
    x = np.vstack([uav, ugv])
    x[:, :2] += rng.uniform(-0.05, 0.05, (2 * per_team, 2)) * spacing
    return x, np.repeat([0, 1], per_team)


def brute_force_broken(start, xn, teams, move, radius):
    """Every limit ``xn`` breaks, by brute force over all pairs."""
    broken = []
    still = np.setdiff1d(np.arange(len(start)), move)
    if np.any(xn[still] != start[still]):
        broken.append("a still robot moved")
    step = np.linalg.norm(xn[move] - start[move], axis=1)
    if np.any(step > radius * (1 + 1e-9)):
        broken.append("a step beyond the ball")
    for i in move:
        low, high = LIMITS.altitude_m[teams[i]]
        if not low - 1e-9 <= xn[i, 2] <= high + 1e-9:
            broken.append(f"robot {i} off its band")
    moved = np.zeros(len(start), dtype=bool)
    moved[move[step > 0]] = True
    d = np.linalg.norm(xn[:, None] - xn[None], axis=2)
    same = teams[:, None] == teams[None]
    close = same & (d < SEP - 1e-9) & (moved[:, None] | moved[None])
    np.fill_diagonal(close, False)
    if np.any(close):
        broken.append(f"{int(close.sum()) // 2} pairs too close")
    return broken


@pytest.mark.parametrize("spacing", [2.0, 0.9, SEP * 1.001])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("cached", [False, True])
def test_projection_keeps_every_limit(spacing, seed, cached):
    """Random targets up to 3 m away (beyond the ball, into team-mates, off the bands),
    sparse and packed layouts, each team moving: the projection keeps every limit."""
    rng = np.random.default_rng(seed)
    x, teams = layout(rng, 25, spacing)
    for team in (0, 1):
        move = np.flatnonzero(teams == team)
        lim = StepLimits.of(teams, LIMITS, np.arange(len(x)), move)
        if cached:
            lim = lim.near(x, 6.0)
        target = x.copy()
        target[move] += rng.normal(0.0, 1.0, (len(move), 3))
        xn = lim.project(x, x, target, 1.0)
        assert brute_force_broken(x, xn, teams, move, 1.0) == []
        assert lim.violation(x, xn, 1.0) == ""
        # from a feasible iterate inside the ball as well
        target2 = xn.copy()
        target2[move] += rng.normal(0.0, 0.5, (len(move), 3))
        xn2 = lim.project(x, xn, target2, 1.0)
        assert brute_force_broken(x, xn2, teams, move, 1.0) == []


@pytest.mark.parametrize("seed", range(3))
def test_cached_pairs_equal_a_fresh_search(seed):
    """Same-team pairs found once at the start and filtered (:meth:`StepLimits.near`) are
    the pairs a brute-force search finds at positions moved up to the step bound, and
    where the slack does not cover a look-up it falls back to a fresh search."""
    rng = np.random.default_rng(seed)
    x, teams = layout(rng, 30, 0.8)
    move = np.flatnonzero(teams == 0)
    lim = StepLimits.of(teams, LIMITS, np.arange(len(x)), move).near(x, 3.0)
    for shift, margin in ((0.3, 0.1), (1.0, 1.0), (2.0, 1.0)):  # the last: beyond the slack
        xn = x.copy()
        off = rng.normal(size=(len(move), 3))
        xn[move] += shift * off / np.linalg.norm(off, axis=1)[:, None]
        mover = np.zeros(len(x), dtype=bool)
        mover[move] = True
        a, b, sep = lim._pairs_within(xn, mover, margin)
        got = {(min(i, j), max(i, j)) for i, j in zip(a, b, strict=True)}
        d = np.linalg.norm(xn[:, None] - xn[None], axis=2)
        want = {(i, j) for i in range(len(x)) for j in range(i + 1, len(x))
                if teams[i] == teams[j] and (mover[i] or mover[j]) and d[i, j] <= SEP + margin}
        assert got == want
        assert np.all(sep == SEP)


def test_candidate_links_equal_a_fresh_search():
    """Links from candidate pairs found once with a reach larger by twice the largest
    move equal the links of a fresh k-d tree search."""
    rng = np.random.default_rng(7)
    x, teams = layout(rng, 40, 1.5)
    candidates = pairs_within(x, 5.0 + 2.0)
    xn = x + rng.uniform(-0.57, 0.57, x.shape)  # each robot within 1 m of x
    fresh = sparse_links(xn, teams, LINKS)
    cand = sparse_links(xn, teams, LINKS, candidates=candidates)
    key = lambda net: {(int(i), int(j)): (w, s) for i, j, w, s in  # noqa: E731
                       zip(net.i, net.j, net.weight, net.slope_per_m, strict=True)}
    assert key(fresh) == key(cand)


def test_pair_law_is_both_laws():
    """One pass of the law over mixed pairs gives each team's law bit for bit."""
    d = np.linspace(0.0, 6.0, 241)
    same = np.arange(len(d)) % 3 == 0
    w, s = pair_law(d, same, LINKS)
    for mask, params in ((same, LINKS.same_team), (~same, LINKS.cross_team)):
        np.testing.assert_array_equal(w[mask], weight(d[mask], params))
        np.testing.assert_array_equal(s[mask], weight_derivative(d[mask], params))


@pytest.mark.parametrize("seed", range(4))
def test_ritz_bound_is_above_lambda2(seed):
    """The bound that rejects a trial without an eigensolve: for any orthonormal basis
    orthogonal to the ones it is at least the trial's lambda_2 (numpy's dense spectrum),
    and with the trial's own lowest eigenvectors it is lambda_2."""
    from groundstation.model.first_order import FirstOrderPlanner
    from groundstation.model.sparse_graph import laplacian

    rng = np.random.default_rng(seed)
    x, teams = layout(rng, 20, 1.5)
    trial = x + rng.uniform(-0.5, 0.5, x.shape)
    net = sparse_links(trial, teams, LINKS)
    full = laplacian(net).toarray()
    vals, vecs = np.linalg.eigh(full)
    ones = np.ones((len(x), 1)) / np.sqrt(len(x))
    raw = rng.normal(size=(len(x), 3))
    basis = np.linalg.qr(raw - ones @ (ones.T @ raw))[0]
    assert FirstOrderPlanner._ritz_bound(net, basis) >= vals[1] - 1e-12
    own = FirstOrderPlanner._ritz_bound(net, vecs[:, 1:4])
    assert own == pytest.approx(vals[1], rel=1e-9)
