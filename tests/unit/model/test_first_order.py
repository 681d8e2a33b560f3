"""First-order best response: sparse eigensolver, limits in true geometry, the case study."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from groundstation.mission import MissionError, parse_mission
from groundstation.model.faults import Faults
from groundstation.model.first_order import FirstOrderPlanner
from groundstation.model.game import planner_for, play
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.planning import Limits, Planner
from groundstation.model.sparse_graph import lowest_eigenpairs
from groundstation.model.vocab import UpdateStatus

ROOT = Path(__file__).resolve().parents[3]
CASE = (ROOT / "missions" / "paper_case_study.toml").read_text()
LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
LIMITS = Limits((0.6325, 0.6325), ((2.0, 4.0), (0.0, 0.0)), 1.0)
TEAMS = np.array([0, 0, 0, 1, 1, 1])
SEP = 0.6325
#: simulate's final lambda_2 on the case study with the SDP (tests/golden).
SDP_CASE_LAMBDA2 = 5.699


def hand_laplacian(x, teams):
    """Dense Laplacian with the link law written out here (not the code under test)."""
    n = len(x)
    a = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            p = LINKS.same_team if teams[i] == teams[j] else LINKS.cross_team
            d = np.linalg.norm(x[i] - x[j])
            if d < p.rho1_m:
                a[i, j] = 1.0
            elif d <= p.rho2_m:
                a[i, j] = np.exp(-p.alpha * (d - p.rho1_m) / (p.rho2_m - p.rho1_m))
    return np.diag(a.sum(axis=1)) - a


def random_cloud(rng, n, side_m):
    x = np.column_stack([rng.uniform(0, side_m, n), rng.uniform(0, side_m, n),
                         rng.uniform(0, 4, n)])
    return x, rng.integers(0, 2, n)


@pytest.mark.parametrize("seed,n", [(0, 40), (1, 260), (2, 300)])
def test_sparse_eigensolver_matches_dense_eigh(seed, n):
    rng = np.random.default_rng(seed)
    x, teams = random_cloud(rng, n, np.sqrt(n) * 1.3)
    lap = hand_laplacian(x, teams)
    want_vals, want_vecs = np.linalg.eigh(lap)
    vals, vecs = lowest_eigenpairs(sp.csr_matrix(lap), 4, dense_max=0)  # force ARPACK
    np.testing.assert_allclose(vals, want_vals[:4], atol=1e-9 * want_vals[-1])
    assert want_vals[2] - want_vals[1] > 1e-6  # simple lambda_2: the vector is defined
    assert abs(vecs[:, 1] @ want_vecs[:, 1]) == pytest.approx(1.0, abs=1e-8)
    warm, _ = lowest_eigenpairs(sp.csr_matrix(lap), 2, v0=want_vecs[:, 1], dense_max=0)
    assert warm[1] == pytest.approx(want_vals[1], rel=1e-9)


@st.composite
def configurations(draw):
    xy = draw(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=6, max_size=6))
    z = draw(st.lists(st.floats(2.0, 4.0), min_size=3, max_size=3))
    x = np.array([[a, b, 0.0] for a, b in xy])
    x[:3, 2] = z
    return x


def separated(x, removed=()):
    """Minimum separation inside each team among robots still in the network."""
    for team in (0, 1):
        idx = [i for i in np.flatnonzero(TEAMS == team) if i not in removed]
        for a in idx:
            for b in idx:
                if a < b and np.linalg.norm(x[a] - x[b]) < SEP:
                    return False
    return True


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(x=configurations(), team=st.sampled_from([0, 1]),
       frozen=st.sampled_from([(), (1,), (4,)]), cut=st.sampled_from([(), ((0, 3),), ((1, 2),)]),
       removed=st.sampled_from([(), (2,), (5,)]))
def test_best_response_keeps_the_limits_and_never_lowers_lambda2(x, team, frozen, cut, removed,
                                                                 lambda2_of):
    assume(separated(x))
    planner = FirstOrderPlanner(TEAMS, LINKS, LIMITS)
    movers = np.flatnonzero(TEAMS == team)
    r = planner.best_response(x, movers, Faults(frozen, cut, removed))
    xn = r.positions_m
    before = lambda2_of(x, TEAMS, LINKS, cut, removed)
    after = lambda2_of(xn, TEAMS, LINKS, cut, removed)
    assert r.lambda2_before == pytest.approx(before, rel=1e-7, abs=1e-9)
    assert r.lambda2_after == pytest.approx(after, rel=1e-7, abs=1e-9)
    assert after >= before - 1e-9
    step = np.linalg.norm(xn - x, axis=1)
    if r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK, UpdateStatus.CONNECTING):
        assert step.max() > 0
    else:
        assert r.status in (UpdateStatus.KEPT, UpdateStatus.FROZEN) and step.max() == 0
    assert separated(xn, removed)
    assert np.all(step <= LIMITS.max_step_m + 1e-9)
    assert np.all((xn[:3, 2] >= 2.0 - 1e-12) & (xn[:3, 2] <= 4.0 + 1e-12))
    assert np.all(xn[3:, 2] == 0.0)
    fixed = [i for i in range(6) if i not in movers or i in frozen or i in removed]
    np.testing.assert_array_equal(xn[fixed], x[fixed])
    assert np.isnan(r.sdp_alpha)


def test_disconnected_network_closes_the_gap():
    x = np.array([[0, 0, 3.0], [1.0, 0, 3.0], [0.5, 1.0, 3.0],
                  [20, 0, 0.0], [21, 0, 0.0], [20.5, 1.0, 0.0]])
    r = FirstOrderPlanner(TEAMS, LINKS, LIMITS).best_response(x, [0, 1, 2])
    gap = lambda y: min(np.linalg.norm(y[i] - y[j]) for i in range(3) for j in range(3, 6))  # noqa: E731
    assert r.status is UpdateStatus.CONNECTING
    assert gap(r.positions_m) == pytest.approx(gap(x) - 1.0, abs=1e-9)  # a full step closer


def test_nobody_can_move_is_frozen():
    x = np.array([[0, 0, 3.0], [1.0, 0, 3.0], [2.0, 0, 3.0],
                  [0, 2, 0.0], [1.0, 2, 0.0], [2.0, 2, 0.0]])
    r = FirstOrderPlanner(TEAMS, LINKS, LIMITS).best_response(
        x, [0, 1, 2], Faults(frozen=[0, 1], removed=[2]))
    assert r.status is UpdateStatus.FROZEN
    np.testing.assert_array_equal(r.positions_m, x)


def test_large_network_uses_the_sparse_path_and_improves():
    rng = np.random.default_rng(7)
    n = 240
    cols = 12
    k = np.arange(n // 2)
    uav = np.column_stack([2.0 * (k % cols), 2.0 * (k // cols), np.full(len(k), 3.0)])
    ugv = np.column_stack([2.0 * (k % cols) + 1.0, 2.0 * (k // cols) + 1.0, np.zeros(len(k))])
    x = np.vstack([uav, ugv]) + np.column_stack([rng.uniform(-0.2, 0.2, (n, 2)), np.zeros(n)])
    teams = np.repeat([0, 1], n // 2)
    r = FirstOrderPlanner(teams, LINKS, LIMITS).best_response(x, np.flatnonzero(teams == 0))
    before = np.linalg.eigvalsh(hand_laplacian(x, teams))[1]
    after = np.linalg.eigvalsh(hand_laplacian(r.positions_m, teams))[1]
    assert r.status in (UpdateStatus.MOVED, UpdateStatus.SHRUNK)
    assert r.lambda2_before == pytest.approx(before, rel=1e-8)
    assert r.lambda2_after == pytest.approx(after, rel=1e-8)
    assert after > before


def test_case_study_equilibrium_is_within_three_percent_of_the_sdp():
    spec = parse_mission(CASE, "case.toml").game_spec()
    planner = FirstOrderPlanner(spec.team_array, spec.links, spec.limits, spec.retries)
    result = play(spec, planner, updates=20, with_team_optimal=False)
    final = result.lambda2[-1]
    assert abs(final - SDP_CASE_LAMBDA2) / SDP_CASE_LAMBDA2 < 0.03
    assert np.all(np.diff(result.lambda2) >= -1e-9)  # nobody ever lowered it


def many_robots(per_team, method=None):
    head = CASE.split("[[teams]]")[0]
    if method is not None:
        head = head.replace("tolerance = 1e-3", f'tolerance = 1e-3\nmethod = "{method}"')

    def team(name, transport, offset, band, z, dx):
        pos = [[2.0 * k + dx, 3.0 * dx, z] for k in range(per_team)]
        return (f'[[teams]]\nname = "{name}"\ntransport = "{transport}"\nperiod = 2\n'
                f"offset = {offset}\nmin_separation_m = 0.6325\naltitude_m = {band}\n"
                f"positions = {pos}\n")

    return head + team("uav", "mavlink", 0, [2.0, 4.0], 3.0, 0.0) + team(
        "ugv", "zenoh", 1, [0.0, 0.0], 0.0, 1.0)


def test_method_key_default_and_choice():
    assert parse_mission(CASE, "case.toml").game.method == "auto"
    spec = parse_mission(CASE, "case.toml").game_spec()
    assert spec.method == "auto" and type(planner_for(spec)) is Planner  # 12 robots: SDP
    assert type(planner_for(parse_mission(many_robots(12), "m.toml").game_spec())) is Planner
    assert type(planner_for(parse_mission(many_robots(13), "m.toml").game_spec())) is \
        FirstOrderPlanner  # 26 robots > 24
    fo = parse_mission(many_robots(3, "first_order"), "m.toml").game_spec()
    assert fo.method == "first_order" and type(planner_for(fo)) is FirstOrderPlanner
    sdp = parse_mission(many_robots(13, "sdp"), "m.toml").game_spec()
    assert type(planner_for(sdp)) is Planner


def test_method_key_refused():
    with pytest.raises(MissionError, match=r"^m\.toml: game\.method: expected one of"):
        parse_mission(many_robots(3, "newton"), "m.toml")
    with pytest.raises(MissionError, match=r"^m\.toml: game\.method: \"sdp\" with 62 robots"):
        parse_mission(many_robots(31, "sdp"), "m.toml")
    assert parse_mission(many_robots(30, "sdp"), "m.toml").game.method == "sdp"  # 60 is fine
    assert parse_mission(many_robots(31), "m.toml").game_spec().planner_method == "first_order"
