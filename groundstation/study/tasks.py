"""One study task: a generated mission played without attack and under each worst-case
attack, transient and persistent, on the code path of ``groundstation simulate``.

:func:`play_mission` runs in a worker process (it is picklable with its :class:`StudyTask`)
and returns plain rows, one per run, that the study's table and statistics are made of.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from groundstation.attack_kinds import KINDS
from groundstation.model.attacks import AttackKind
from groundstation.model.game import GameResult, planner_for, play
from groundstation.results.document import results_dict
from groundstation.simulate import scenarios
from groundstation.study.generate import MissionShape, generate

#: The paper's attack windows (section VII): a transient attack at update 6 for 2 updates,
#: a persistent one from update 10 to the end.
TRANSIENT = (6, 2)
PERSISTENT = (10, 0)
MODES = {"transient": TRANSIENT, "persistent": PERSISTENT}

#: Compiled SDP planners of this worker, by what they depend on (every mission of a study
#: shares teams, laws and limits, so each worker compiles its SDPs once).
_PLANNERS: dict[tuple, object] = {}


@dataclass(frozen=True)
class StudyTask:
    """Mission ``index`` of the study with ``seed``: its ``shape``, the attack ``kinds`` to
    play (each transient and persistent), and whether to compute the team optimum."""

    shape: MissionShape
    seed: int
    index: int
    kinds: tuple[str, ...] = KINDS
    team_optimal: bool = True


def _planner(spec):
    if spec.planner_method == "first_order":  # its eigensolver warm-starts: one per mission
        return planner_for(spec)
    key = (tuple(spec.team_array), spec.links, spec.limits, spec.retries, spec.edm_condition,
           spec.lmi_subspace)
    if key not in _PLANNERS:
        _PLANNERS[key] = planner_for(spec)
    return _PLANNERS[key]


def _cross_weight(spec, positions_m: np.ndarray, skip: set[int]) -> float:
    """Total weight of the cross-team links, not counting robots in ``skip`` (at an
    equilibrium every cross pair is within reach, so a count says nothing; the weight
    says how strongly the two layers hold together)."""
    w = spec.weights(positions_m)
    t = spec.team_array
    cross = np.where(t[:, None] != t[None, :], w, 0.0)
    for i in skip:
        cross[i, :] = cross[:, i] = 0.0
    return float(np.triu(cross, 1).sum())


def _targets(doc_attack: dict, ids: list[str]) -> set[int]:
    t = doc_attack["target"]
    return {ids.index(v) for v in (t if isinstance(t, list) else [t])}


def _row(task: StudyTask, layout: str, name: str, kind: str, mode: str, doc: dict) -> dict:
    return {
        "mission": task.index, "name": name, "layout": layout, "attack": kind, "mode": mode,
        "robots": task.shape.uavs + task.shape.ugvs,
        "initial_lambda2": doc["initial_lambda2"], "final_lambda2": doc["final_lambda2"],
        "converged_at": doc["converged_at"],
        "lambda2": [u["lambda2"] for u in doc["updates"]],
    }


def play_mission(task: StudyTask) -> dict:
    """Play ``task``'s mission: ``{"index", "name", "layout", "toml", "rows", "cpu_s"}``, rows
    being one dict per run (``attack`` "none" first, then each kind and mode), ``cpu_s`` the
    worker process's CPU seconds for the mission (the SDPs' compilation included, if any)."""
    cpu0 = time.process_time()
    text, mission = generate(task.shape, task.seed, task.index)
    layout = text.split(": ", 1)[1].split(" layout", 1)[0]
    spec0 = mission.game_spec()
    planner = _planner(spec0)
    n = task.shape.updates
    base_m = mission.with_attacks(())
    # the attacked games begin as the attack-free one: each continues from its first updates
    base: GameResult = play(base_m.game_spec(), planner, n, with_team_optimal=task.team_optimal,
                            prefixes_at={s - 1 for s, _ in MODES.values() if 1 < s <= n})
    prefix = {p.updates: p for p in base.prefixes}
    base_doc = results_dict(base, base_m)
    rows = [_row(task, layout, mission.name, "none", "none", base_doc)]
    opt = base_doc["team_optimal_lambda2"]
    rows[0].update({"team_optimal_lambda2": opt, "equilibrium_over_optimum":
                    base_doc["equilibrium_fraction_of_team_optimal"]})
    ids = list(mission.vehicle_ids)
    base_l2 = np.array([u["lambda2"] for u in base_doc["updates"]])
    for kind in task.kinds:
        for mode, (start, duration) in MODES.items():
            if start > n:
                continue
            (m,) = scenarios(mission, kind, n, start, duration).values()
            result = play(m.game_spec(), planner, n, with_team_optimal=False,
                          start=prefix.get(start - 1))
            doc = results_dict(result, m)
            (a,) = doc["attack_analysis"]
            res = a["resilience"]
            l2 = np.array([u["lambda2"] for u in doc["updates"]])
            loss = base_l2 - l2
            worst = int(np.argmax(loss[start - 1:])) + start - 1
            end = n if duration == 0 else min(n, start + duration - 1)  # last attacked update
            skip = _targets(a, ids)
            row = _row(task, layout, mission.name, AttackKind(kind).value, mode, doc)
            row.update({
                "start_update": start, "duration_updates": duration,
                "target": "-".join(a["target"]) if isinstance(a["target"], list) else a["target"],
                "pre_attack": res["pre_attack"], "drop_at_onset": res["drop_at_onset"],
                "worst_lambda2": res["worst"], "updates_to_recover": res["updates_to_recover"],
                "recovered_fraction": res["recovered_fraction"],
                "loss_at_onset": float(loss[start - 1]),
                "max_loss": float(loss[worst]), "max_loss_update": worst + 1,
                "final_loss": float(loss[-1]),
                "cross_weight_attacked": _cross_weight(
                    spec0, result.updates[end - 1].positions_m, skip),
                "cross_weight_baseline": _cross_weight(
                    spec0, base.updates[end - 1].positions_m, skip),
            })
            rows.append(row)
    return {"index": task.index, "name": mission.name, "layout": layout, "toml": text,
            "rows": rows, "cpu_s": time.process_time() - cpu0}
