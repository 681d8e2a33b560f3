"""results.json follows the contract; plots are written."""

import json
from pathlib import Path

import pytest

from groundstation.mission import load_mission
from groundstation.model.attacks import AttackKind
from groundstation.model.game import play
from groundstation.model.schedule import AttackSpec
from groundstation.results import plots
from groundstation.results.document import check_results, results_dict, write_results

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def mission():
    return load_mission(ROOT / "missions" / "paper_case_study.toml")


def test_results_document_follows_the_contract(mission, tmp_path):
    m = mission.with_attacks((AttackSpec(AttackKind.JAM, 2, 1),))
    result = play(m.game_spec(), updates=4, with_team_optimal=False)
    doc = results_dict(result, m)
    path = write_results(tmp_path / "results.json", doc)
    loaded = json.loads(path.read_text())
    assert check_results(loaded) == []
    assert loaded["vehicles"][0] == "uav1" and loaded["teams"][-1] == "ugv"
    assert [u["k"] for u in loaded["updates"]] == [1, 2, 3, 4]
    assert loaded["updates"][0]["attack"] is None
    jam = loaded["updates"][1]["attack"]
    assert jam["kind"] == "jam" and len(jam["target"]) == 2
    assert loaded["updates"][2]["attack"] is None
    assert loaded["updates"][1]["attacks"] == [jam]
    assert {u["status"] for u in loaded["updates"]} <= {"moved", "shrunk", "connecting", "kept"}
    assert "lambda2_truth" not in loaded and "converged_at_strict" not in loaded
    analysis = loaded["attack_analysis"][0]
    assert analysis["target"] == jam["target"]
    assert analysis["candidates"][0]["score"] >= analysis["candidates"][-1]["score"]
    assert loaded["updates"][0]["solver_ms"] <= loaded["updates"][0]["solve_ms"]


def test_check_results_finds_contract_breaks():
    assert "missing updates" in check_results({"vehicles": [], "teams": []})
    doc = {"vehicles": ["a"], "teams": ["t"], "initial_lambda2": 0, "converged_at": None,
           "team_optimal_lambda2": None,
           "updates": [{"k": 2, "team": "t", "lambda2": 0, "sdp_alpha": 0, "status": "moved",
                        "solve_ms": 1, "solver_ms": 1, "positions": [[0, 0]], "attack": None}]}
    problems = check_results(doc)
    assert any("expected 1" in p for p in problems)
    assert any("not 1 x 3" in p for p in problems)


def test_plots_are_png(mission, tmp_path):
    result = play(mission.game_spec(), updates=2, with_team_optimal=False)
    doc = results_dict(result, mission)
    for path in (plots.configuration_figure(doc, mission.links, tmp_path / "a.png"),
                 plots.lambda2_figure(doc, tmp_path / "b.png"),
                 plots.attacks_figure({"none": doc}, tmp_path / "c.png", "t")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
