"""`simulate --attack all` on the case study plays the same game as the golden file records.

The golden file was written by ``tests/golden/regenerate.py`` before the refactoring that
this test guards; the game is deterministic (Clarabel, no randomness), so positions and
lambda_2 agree to solver precision and ``converged_at`` exactly.
"""

import json

import numpy as np
import pytest
from regenerate import GOLDEN, RUNS, play

GOLD = json.loads(GOLDEN.read_text())["runs"]


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    return play(tmp_path_factory.mktemp("golden"))


@pytest.mark.parametrize("run", RUNS)
def test_same_game_as_golden(played, run):
    got, want = played[run], GOLD[run]
    assert got["converged_at"] == want["converged_at"]
    assert got["attack"] == want["attack"]
    assert len(got["lambda2"]) == len(want["lambda2"]) == 20
    np.testing.assert_allclose(got["lambda2"], want["lambda2"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.array(got["positions"]), np.array(want["positions"]),
                               rtol=0, atol=1e-6)
