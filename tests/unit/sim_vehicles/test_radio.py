"""Radio model: quality from the link law, jamming, flooding, neighbour tables, packet loss."""

from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.model.links import weight, weight_matrix
from sim_vehicles.radio import JamState, NeighbourTable, drop, link_quality, reception

ROOT = Path(__file__).resolve().parents[3]

MISSION = load_mission(ROOT / "missions" / "paper_case_study.toml")
LINKS = MISSION.links


@pytest.mark.parametrize("d", [0.5, 1.0, 1.7, 2.9, 2.999, 4.2, 6.0])
def test_quality_is_the_link_law(d):
    rx, tx = np.zeros(3), np.array([0.0, d * 0.6, d * 0.8])
    assert link_quality(rx, tx, True, LINKS) == pytest.approx(float(weight(d, LINKS.same_team)))
    assert link_quality(rx, tx, False, LINKS) == pytest.approx(
        float(weight(d, LINKS.cross_team)))


def test_quality_matches_weight_matrix_of_the_mission():
    x, teams, ids = MISSION.positions_enu_m, MISSION.team_index, MISSION.vehicle_ids
    w = weight_matrix(x, teams, LINKS)
    jam = JamState()
    for i in range(len(ids)):
        for j in range(len(ids)):
            if i != j:
                q = reception(ids[i], x[i], MISSION.team_of[i], ids[j], x[j],
                              MISSION.team_of[j], LINKS, jam, 0.0)
                assert q == pytest.approx(w[i, j])


def test_jammed_link_is_silent_both_ways_until_expiry():
    jam = JamState()
    jam.jam_link("uav1", "ugv1", until_t_s=10.0)
    assert not jam.heard("uav1", "ugv1", 5.0) and not jam.heard("ugv1", "uav1", 5.0)
    assert jam.heard("uav1", "ugv2", 5.0)
    assert jam.heard("uav1", "ugv1", 10.0)
    assert reception("uav1", np.zeros(3), "uav", "ugv1", np.zeros(3), "ugv", LINKS, jam,
                     5.0) == 0.0
    jam.jam_link("ugv1", "uav1", None)
    assert not jam.heard("uav1", "ugv1", 1e9)
    assert jam.active(0.0) == ([("uav1", "ugv1")], [])
    with pytest.raises(ValueError):
        jam.jam_link("uav1", "uav1", None)


def test_flooded_node_hears_nothing_and_is_heard_by_nobody():
    jam = JamState()
    jam.flood("ugv3", until_t_s=4.0)
    for other in ("uav1", "ugv2", "ugv4"):
        assert not jam.heard("ugv3", other, 3.9)
        assert not jam.heard(other, "ugv3", 3.9)
        assert jam.heard("ugv3", other, 4.0)
    assert jam.heard("uav1", "ugv2", 3.9)
    assert not jam.heard("uav1", "uav1", 0.0)


def test_neighbour_window_expiry():
    table = NeighbourTable(window_s=1.0)
    table.observe("a", 0.5, 0.0)
    table.observe("b", 0.9, 0.6)
    table.observe("c", 0.0, 0.6)  # not heard at all
    assert table.neighbours(0.8) == {"a": 0.5, "b": 0.9}
    assert table.neighbours(1.05) == {"b": 0.9}
    table.observe("a", 0.4, 1.1)
    assert table.neighbours(1.2) == {"a": 0.4, "b": 0.9}
    assert table.neighbours(2.5) == {}
    with pytest.raises(ValueError):
        NeighbourTable(0.0)


def test_drop_probability():
    rng = np.random.default_rng(5)
    n = sum(drop(rng, 0.2) for _ in range(20000))
    assert 0.18 < n / 20000 < 0.22
    assert not any(drop(rng, 0.0) for _ in range(100))
    assert all(drop(rng, 1.0) for _ in range(100))
    with pytest.raises(ValueError):
        drop(rng, 1.5)
