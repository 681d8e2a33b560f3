"""The study's mission generator: every mission a connected, separated start that
`groundstation simulate` reads, reproducible per (seed, index) whatever the order."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from groundstation.mission import parse_mission
from groundstation.model.links import LinkModel, LinkParams
from groundstation.study.generate import GenerateError, MissionShape, generate, parse_size


def law(d: float, p: LinkParams) -> float:
    if d < p.rho1_m:
        return 1.0
    if d <= p.rho2_m:
        return math.exp(-p.alpha * (d - p.rho1_m) / (p.rho2_m - p.rho1_m))
    return 0.0


def fiedler(x: np.ndarray, teams: np.ndarray, links: LinkModel) -> float:
    """lambda_2 of the weighted graph, built here with networkx from the law by hand."""
    g = nx.Graph()
    g.add_nodes_from(range(len(x)))
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            p = links.same_team if teams[i] == teams[j] else links.cross_team
            w = law(float(np.linalg.norm(x[i] - x[j])), p)
            if w > 0:
                g.add_edge(i, j, weight=w)
    return float(np.sort(np.linalg.eigvalsh(nx.laplacian_matrix(g, weight="weight").toarray()))[1])


@pytest.mark.parametrize("layout", ["strip", "cluster", "mixed"])
def test_every_mission_is_connected_separated_and_in_its_band(layout):
    shape = MissionShape(uavs=5, ugvs=4, layout=layout)
    for i in range(12):
        text, m = generate(shape, 7, i)
        x, teams = m.positions_enu_m, m.team_index
        assert fiedler(x, teams, shape.links) > 0, (layout, i)
        for t in (0, 1):
            pts = x[teams == t]
            d = [np.linalg.norm(a - b) for k, a in enumerate(pts) for b in pts[k + 1:]]
            assert min(d) >= shape.min_separation_m - 1e-3  # TOML keeps 3 decimals
        assert np.all((x[teams == 0, 2] >= 2.0) & (x[teams == 0, 2] <= 4.0))
        assert np.all(x[teams == 1, 2] == 0.0)
        assert parse_mission(text, "again").positions_enu_m.tolist() == x.tolist()
        if layout != "mixed":
            assert f"{layout} layout" in text.splitlines()[0]


def test_a_mission_depends_on_its_seed_and_index_only():
    shape = MissionShape()
    forward = [generate(shape, 3, i)[0] for i in range(6)]
    backward = [generate(shape, 3, i)[0] for i in reversed(range(6))][::-1]
    assert forward == backward
    assert len(set(forward)) == 6
    assert generate(shape, 4, 0)[0] != forward[0]


def test_layouts_mix_and_scale_with_the_link_law():
    shape = MissionShape(layout="mixed")
    first = {generate(shape, 1, i)[0].split(": ")[1].split(" layout")[0] for i in range(20)}
    assert first == {"strip", "cluster"}
    wide = LinkModel(LinkParams(2.0, 6.0, 5.0), LinkParams(3.0, 10.0, 4.0))
    small = generate(MissionShape(layout="strip"), 1, 0)[1].positions_enu_m
    big_m = generate(MissionShape(layout="strip", links=wide), 1, 0)[1]
    big = big_m.positions_enu_m
    assert np.ptp(big[:, 0]) > 1.5 * np.ptp(small[:, 0])  # rows spaced by the law's reach
    assert big_m.links == wide


@pytest.mark.parametrize("text,needle", [("6x6", "UAVS+UGVS"), ("0+3", "at least one"),
                                         ("a+b", "UAVS+UGVS"), ("6", "UAVS+UGVS")])
def test_a_bad_size_is_one_line_naming_the_flag(text, needle):
    with pytest.raises(GenerateError, match="--size") as e:
        parse_size(text)
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert parse_size("12+3") == (12, 3)


def test_a_law_too_short_for_the_separation_is_refused():
    tiny = LinkModel(LinkParams(0.1, 0.3, 5.0), LinkParams(0.1, 0.3, 4.0))
    with pytest.raises(GenerateError, match="no connected"):
        generate(MissionShape(uavs=4, ugvs=4, layout="strip", links=tiny), 0, 0)
