"""The SDP's EDM condition: full, reduced (per-neighbourhood cones) and off.

Feasibility is judged in displacement space (the SDP's constraints with D pinned) against
criteria derived here from geometry: for three robots the EDM condition on squared
distances is the triangle inequality on their square roots.
"""

import itertools
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from groundstation.mission import MissionError, parse_mission
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.planning import Planner
from groundstation.model.sdp import BestResponseSdp, Topology
from groundstation.model.spec import Limits

D_M2 = 0.4  # separation of the two movers, squared
LINKS = LinkModel(LinkParams(1.0, 3.0, 5.0), LinkParams(1.5, 5.0, 4.0))
LIMITS = Limits((0.6325, 0.6325), ((2.0, 4.0), (0.0, 0.0)), 1.0)


def feasible(sdp: BestResponseSdp, x: np.ndarray, d0: np.ndarray) -> bool:
    """Whether the SDP's constraints admit displacements d0 (m, 3) at positions x."""
    n, m = len(x), len(d0)
    zero = np.zeros((n, n))
    sdp.solve(x, zero, zero, np.full(m, 10.0), np.full(m, -10.0), np.full(m, 10.0))
    pinned = cp.Problem(cp.Minimize(0), sdp.problem.constraints + [sdp.D == d0])
    with warnings.catch_warnings():  # an inaccurate answer shows in the status
        warnings.simplefilter("ignore", UserWarning)
        pinned.solve(solver=cp.CLARABEL)
    assert pinned.status in (cp.OPTIMAL, cp.INFEASIBLE, cp.OPTIMAL_INACCURATE,
                             cp.INFEASIBLE_INACCURATE), pinned.status
    return pinned.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def zlin(x: np.ndarray, dx: np.ndarray, i: int, j: int) -> float:
    """The paper's linearised squared distance, written out."""
    e = x[i] - x[j]
    return float(e @ e + 2.0 * e @ (dx[i] - dx[j]))


def three_robot_margin(x: np.ndarray, dx: np.ndarray) -> float:
    """> 0: an EDM Z <= Zlin with Z_01 >= d exists (robots 0, 1 move, 2 is fixed); < 0: none.

    For three points Z is an EDM iff sqrt(Z) obeys the triangle inequality; raising
    Z_02, Z_12 to their bounds only helps sqrt(Z_01) <= sqrt(Z_02) + sqrt(Z_12), and the
    other two inequalities can always be met by lowering the larger of Z_02, Z_12.
    """
    a, b, c = zlin(x, dx, 0, 1), zlin(x, dx, 0, 2), zlin(x, dx, 1, 2)
    if min(b, c) < 0:
        return min(b, c)
    return min(a - D_M2, math.sqrt(b) + math.sqrt(c) - math.sqrt(D_M2))


def three_robots(mode):
    return BestResponseSdp(Topology(3, (0, 1), ((0, 1),), (D_M2,)), edm=mode)


# Both movers head for the fixed robot (the linear model says 0.1 m from it) while
# sliding sideways (the linear model keeps them 1.1 m apart): no Euclidean geometry
# has that, though the true positions after the step are 1.14 m apart.
X3 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
D3 = np.array([[-0.495, -0.3, 0.0], [-0.3, -0.495, 0.0]])


@pytest.mark.parametrize("mode", ["full", "reduced"])
def test_a_non_euclidean_linearisation_is_refused_where_the_condition_is_exact(mode):
    assert three_robot_margin(X3, np.vstack([D3, [0, 0, 0]])) < -0.3  # derived: 2*0.1 < 0.63
    assert not feasible(three_robots(mode), X3, D3)
    assert feasible(three_robots("off"), X3, D3)  # Zlin_01 = 1.22 >= d: only the EDM refuses


@pytest.mark.parametrize("mode", ["full", "reduced"])
def test_three_robot_feasibility_is_the_triangle_inequality(mode):
    rng = np.random.default_rng(7)
    sdp, checked = three_robots(mode), 0
    while checked < 12:
        x = rng.uniform(-1.5, 1.5, (3, 3))
        dx = np.vstack([rng.uniform(-0.8, 0.8, (2, 3)), [0, 0, 0]])
        margin = three_robot_margin(x, dx)
        if abs(margin) < 0.05 or np.linalg.norm(x[0] - x[1]) ** 2 < D_M2:
            continue
        assert feasible(sdp, x, dx[:2]) == (margin > 0), (x, dx, margin)
        checked += 1


def test_real_points_are_feasible_in_every_mode():
    """Not moving: Zlin is the EDM of the current, well-separated points."""
    rng = np.random.default_rng(3)
    g = np.array(list(itertools.product(range(3), range(3))), dtype=float) * 1.5
    x = np.column_stack([g + rng.uniform(-0.2, 0.2, g.shape), rng.uniform(0, 1, len(g))])
    topo = Topology(9, (0, 1, 2, 3), tuple((i, j) for i in range(4) for j in range(i + 1, 4)),
                    (D_M2,) * 6)
    for mode in ("full", "reduced", "off"):
        assert feasible(BestResponseSdp(topo, edm=mode), x, np.zeros((4, 3))), mode


def test_reduced_contains_the_full_feasible_set():
    """Beyond a neighbourhood (9 robots, 7 per cone) every full-feasible step stays feasible."""
    rng = np.random.default_rng(11)
    topo = Topology(9, (0, 1, 2), ((0, 1), (0, 2), (1, 2)), (D_M2,) * 3)
    full, reduced = BestResponseSdp(topo, edm="full"), BestResponseSdp(topo, edm="reduced")
    grid = np.array(list(itertools.product(range(3), range(3))), dtype=float)
    accepted = 0
    for _ in range(20):
        x = np.column_stack([grid + rng.uniform(-0.3, 0.3, grid.shape), rng.uniform(0, 1, 9)])
        d0 = rng.uniform(-0.6, 0.6, (3, 3))
        try:
            f = feasible(full, x, d0)
        except cp.error.SolverError:  # Clarabel cannot always certify the n x n cone empty
            continue
        if f:
            accepted += 1
            assert feasible(reduced, x, d0)
    assert accepted >= 5


@pytest.mark.parametrize("seed", [0, 1])
def test_reduced_best_response_keeps_separation_step_and_altitude(seed):
    rng = np.random.default_rng(seed)
    per = 5
    k = np.arange(per)
    uav = np.column_stack([1.2 * k, rng.uniform(-0.3, 0.3, per), rng.uniform(2.2, 3.8, per)])
    ugv = np.column_stack([1.2 * k + 0.6, rng.uniform(1.0, 1.6, per), np.zeros(per)])
    x, teams = np.vstack([uav, ugv]), np.repeat([0, 1], per)
    planner = Planner(teams, LINKS, LIMITS, edm="reduced")
    for team in (0, 1):
        movers = np.flatnonzero(teams == team)
        r = planner.best_response(x, movers)
        assert str(r.status) in ("moved", "shrunk"), r.reason
        step = np.linalg.norm(r.positions_m - x, axis=1)
        assert np.all(step <= LIMITS.max_step_m + 1e-9)
        assert np.all(step[teams != team] == 0.0)
        lo, hi = LIMITS.altitude_m[team]
        assert np.all((r.positions_m[movers, 2] >= lo - 1e-9)
                      & (r.positions_m[movers, 2] <= hi + 1e-9))
        for i, j in itertools.combinations(range(len(x)), 2):
            if teams[i] == teams[j]:
                assert math.dist(r.positions_m[i], r.positions_m[j]) >= 0.6325 - 1e-9
        x = r.positions_m
    assert planner.compiled == 2  # new neighbourhoods are Parameters, not a new problem
    assert next(iter(planner._cache.values())).is_dpp()


CASE = """
name = "edm-key"
origin = { lat_deg = 47.0, lon_deg = 8.0, alt_m = 400.0 }
[links.same_team]
rho1_m = 1.0
rho2_m = 3.0
alpha = 5.0
[links.cross_team]
rho1_m = 1.5
rho2_m = 5.0
alpha = 4.0
[game]
updates = 2
max_step_m = 1.0
slot_s = 2.0
tolerance = 1e-3
EDM
[[teams]]
name = "uav"
transport = "mavlink"
period = 2
offset = 0
min_separation_m = 0.6325
altitude_m = [2.0, 4.0]
positions = [[0.0, 0.0, 3.0], [2.0, 0.0, 3.0]]
[[teams]]
name = "ugv"
transport = "zenoh"
period = 2
offset = 1
min_separation_m = 0.6325
altitude_m = [0.0, 0.0]
positions = [[1.0, 1.0, 0.0], [3.0, 1.0, 0.0]]
"""


@pytest.mark.parametrize("value, want", [("true", True), ("false", False), ('"full"', "full"),
                                         ('"reduced"', "reduced"), ('"off"', "off"), ("", True)])
def test_mission_key_takes_modes_and_bools(value, want):
    text = CASE.replace("EDM", f"edm_condition = {value}" if value else "")
    assert parse_mission(text).game_spec().edm_condition == want


@pytest.mark.parametrize("value", ['"partial"', "1", '["full"]'])
def test_mission_key_refuses_anything_else_in_one_line(value):
    with pytest.raises(MissionError) as err:
        parse_mission(CASE.replace("EDM", f"edm_condition = {value}"))
    msg = str(err.value)
    assert "game.edm_condition" in msg and "reduced" in msg and "\n" not in msg


def test_game_spec_and_sdp_refuse_an_unknown_mode():
    from dataclasses import replace

    spec = parse_mission(CASE.replace("EDM", "")).game_spec()
    with pytest.raises(ValueError, match="edm condition"):
        replace(spec, edm_condition="partial")
    with pytest.raises(ValueError, match="edm condition"):
        BestResponseSdp(Topology(3, (0, 1), ((0, 1),), (D_M2,)), edm="partial")
