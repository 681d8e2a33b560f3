"""Drill scoring: GNSS noise floor of lambda_2, strict and noise-tolerant equilibrium, the document."""

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.drill.score import drill_document, noise_floor
from groundstation.mission import load_mission
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.schedule import TeamSchedule
from groundstation.model.spec import GameSpec, Limits
from groundstation.protocol.picture import PlanRecord
from groundstation.results.document import check_results

ROOT = Path(__file__).resolve().parents[3]
LAW = LinkParams(1.0, 3.0, 5.0)  # exp(-2.5 (d - 1)) on [1, 3] m


def pair(positions, band, noise_m=0.02):
    """Two robots of one team with the given altitude band and GNSS noise."""
    return GameSpec(vehicle_ids=("a1", "a2"), team_index=(0, 0), team_names=("a",),
                    start_positions_enu_m=tuple(positions), links=LinkModel(LAW, LAW),
                    limits=Limits((0.5,), (band,), 1.0), schedules=(TeamSchedule(1, 0),),
                    updates=4, tolerance=1e-3, gnss_noise_m=(noise_m,))


def test_noise_floor_of_a_pair_in_the_exponential_range():
    # lambda_2 = 2 w(d); a distance error of sqrt(2) sigma changes it by alpha/span * that:
    # relative standard deviation 2.5 * sqrt(2) * 0.02 = 0.0707 (along the pair's axis)
    spec = pair([(0.0, 0.0, 3.0), (2.0, 0.0, 3.0)], (2.0, 4.0))
    assert noise_floor(spec, spec.start_m, samples=400) == pytest.approx(2.5 * math.sqrt(2) * 0.02,
                                                                         rel=0.15)


def test_ground_robots_have_no_vertical_noise():
    # stacked 2 m apart: only vertical errors change the distance to first order
    stacked = [(0.0, 0.0, 0.0), (0.0, 0.0, 2.0)]
    flying = pair(stacked, (0.0, 4.0))
    grounded = pair(stacked, (0.0, 0.0))
    assert noise_floor(flying, flying.start_m) == pytest.approx(0.0707, rel=0.15)
    assert noise_floor(grounded, grounded.start_m) < 0.005


def test_noise_floor_is_zero_where_noise_cannot_matter():
    close = pair([(0.0, 0.0, 3.0), (0.3, 0.0, 3.0)], (2.0, 4.0))   # full weight below 1 m
    assert noise_floor(close, close.start_m) == pytest.approx(0.0, abs=1e-12)
    apart = pair([(0.0, 0.0, 3.0), (9.0, 0.0, 3.0)], (2.0, 4.0))   # no link: lambda_2 = 0
    assert noise_floor(apart, apart.start_m) == 0.0
    quiet = pair([(0.0, 0.0, 3.0), (2.0, 0.0, 3.0)], (2.0, 4.0), noise_m=0.0)
    assert noise_floor(quiet, quiet.start_m) == 0.0


@pytest.fixture(scope="module")
def mission():
    return load_mission(ROOT / "missions" / "paper_case_study.toml")


def samples(mission, series, positions=None):
    x = (mission.positions_enu_m if positions is None else positions).tolist()
    return [{"k": k, "positions": x, "lambda2_truth": v, "lambda2_believed": 0.9 * v}
            for k, v in enumerate(series, start=1)]


def test_strict_and_noise_tolerant_equilibrium(mission):
    # 1% gain per update: above the 0.1% tolerance, below twice the GNSS noise floor of the
    # start configuration (lambda_2 = 0.016 with 2 cm noise moves by more than 1%)
    series = [0.0160 * 1.01**k for k in range(1, 7)]
    doc = drill_document(mission, samples(mission, series), 0.016, mission.positions_enu_m, {}, {})
    assert doc["tolerance"] == 1e-3 and doc["noise_tolerance"] > 0.01
    assert doc["noise_floor"] > 0.005
    assert doc["converged_at_strict"] is None
    assert doc["converged_at"] == 0
    # a clustered network (every pair within 1 m: full weights) has no noise floor
    cluster = np.array([[0.05 * i, 0.0, 0.0] for i in range(12)])
    flat = [2.0, 2.5, 2.5, 2.5, 2.5, 2.5]
    doc = drill_document(mission, samples(mission, flat, cluster), 1.0, mission.positions_enu_m, {}, {})
    assert doc["noise_floor"] == pytest.approx(0.0, abs=1e-12)
    assert doc["converged_at"] == doc["converged_at_strict"] == 2


def test_drill_document_is_the_results_contract_with_truth_and_belief(mission):
    plan = PlanRecord("uav", 1, 2.0, 0.016, 0.02, 0.5, "moved", "", 30.0, 20.0, 45.0, {}, ("uav3",), ())
    series = [0.02, 0.03, 0.04]
    doc = drill_document(mission, samples(mission, series), 0.016, mission.positions_enu_m,
                         {("uav", 1): plan}, {"wall_s": 12.5}, team_optimal_lambda2=0.05)
    assert check_results(doc) == []
    ups = doc["updates"]
    assert [u["team"] for u in ups] == ["uav", "ugv", "uav"]
    assert [u["status"] for u in ups] == ["moved", "no plan received", "no plan received"]
    assert [u["lambda2_before"] for u in ups] == [0.016, 0.02, 0.03]
    assert [u["lambda2_truth"] for u in ups] == series == doc["lambda2_truth"]
    assert doc["lambda2_believed"] == pytest.approx([0.9 * v for v in series])
    assert ups[0]["latency_ms"] == 45.0 and ups[0]["lost"] == ["uav3"] and ups[0]["sdp_alpha"] == 0.5
    assert ups[1]["solve_ms"] is None and ups[1]["sdp_alpha"] is None
    assert all(u["attack"] is None and u["attacks"] == [] for u in ups)
    assert doc["attack_analysis"] == []
    assert doc["final_lambda2"] == 0.04 and doc["wall_s"] == 12.5
    assert doc["equilibrium_fraction_of_team_optimal"] == pytest.approx(0.8)


def test_believed_lambda2_removes_a_robot_while_a_flooding_alert_is_in_force():
    """Three UGVs in a row 1.5 m apart and a fourth that hears no one (flooded): the picture
    alone is disconnected (0); while ugv's flooding alert on ugv4 is in force the BELIEVED
    lambda_2 is the row's, written out: weights w (1.5 m) and e (ugv1-ugv3, 3 m, unheard but
    kept at its model weight, below what a radio surely hears), eigenvector (1, 0, -1) of
    eigenvalue w + 2e; cleared, 0."""
    from groundstation.drill.score import Scoreboard
    from groundstation.mission import parse_mission
    from groundstation.protocol.payload import encode
    from groundstation.protocol.picture import Alert, PictureTrack
    from groundstation.protocol.vocab import AlertKind, Mode

    case = (ROOT / "missions" / "paper_case_study.toml").read_text()  # its laws and game
    head = case[:case.index("[[teams]]")].replace("[game]", "[radio]\nquality_noise = 0.0\n\n[game]")
    text = head + (
        '[[teams]]\nname = "ugv"\ntransport = "zenoh"\nperiod = 1\noffset = 0\n'
        'min_separation_m = 0.5\naltitude_m = [0.0, 0.0]\n'
        "positions = [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 1.5, 0.0]]\n")
    board = Scoreboard(parse_mission(text, "row.toml"), wall=lambda: 10.0)
    w = math.exp(-5.0 * 0.5 / 2.0)  # the law at 1.5 m
    e = math.exp(-5.0)  # ... and at 3 m
    heard = {"ugv1": {"ugv2": w}, "ugv2": {"ugv1": w, "ugv3": w}, "ugv3": {"ugv2": w}, "ugv4": {}}
    pos = {"ugv1": (0.0, 0.0, 0.0), "ugv2": (1.5, 0.0, 0.0), "ugv3": (3.0, 0.0, 0.0),
           "ugv4": (3.0, 1.5, 0.0)}
    for v in pos:
        board.picture.on_sample(f"picture/ugv/track/{v}", encode(PictureTrack(
            "ugv", v, 1.0, pos[v], heard[v], Mode.OFFBOARD, True, True, 0.0)))
    assert board.lambda2_believed() == pytest.approx(0.0, abs=1e-9)

    def alert(active):
        board.picture.on_sample("picture/ugv/alert", encode(Alert(
            "ugv", 2.0, 2, AlertKind.FLOODING, ("ugv4",), active, {}, "flooded")))

    alert(True)
    assert board.lambda2_believed() == pytest.approx(w + 2 * e, rel=1e-9)
    alert(False)
    assert board.lambda2_believed() == pytest.approx(0.0, abs=1e-9)
