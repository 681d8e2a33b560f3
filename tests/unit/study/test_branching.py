"""A study mission's rows are the same whether its attacked games branch from the attack-free
one or are each played from the start (as the study played them before it branched).

Tolerance: none, bit for bit (the reason is in tests/unit/model/test_game_branch.py): the
rows, and with them study.json, are computed from the same updates.
"""

from __future__ import annotations

import pytest

from groundstation.model import game
from groundstation.study import tasks
from groundstation.study.generate import MissionShape
from groundstation.study.tasks import StudyTask, play_mission

SHAPE = MissionShape(uavs=3, ugvs=3, updates=12)


def replaying(spec, planner=None, updates=None, *, start=None, **kw):
    return game.play(spec, planner, updates, **kw)  # the prefix ignored: played again


@pytest.mark.parametrize("index", [0, 1])
def test_branched_attacked_games_give_the_rows_of_replayed_ones(monkeypatch, index):
    task = StudyTask(SHAPE, 5, index)
    branched = play_mission(task)
    monkeypatch.setattr(tasks, "play", replaying)
    replayed = play_mission(task)
    assert [(r["attack"], r["mode"]) for r in branched["rows"]] == \
        [("none", "none")] + [(k, m) for k in ("gps", "jam", "dos")
                              for m in ("transient", "persistent")]
    assert branched["rows"] == replayed["rows"]
    assert branched["toml"] == replayed["toml"]
