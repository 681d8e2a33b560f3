"""The planner's slow-drift watch on the case study as it stands after 10 updates (every robot
on 7-10 links of the law's slope): tables drawn from the link law written out by hand
(detection_truth.py), fixes with or without a lie, scan after scan."""

import json
from pathlib import Path

import numpy as np
from detection_truth import NOISE, TEAMS, neighbour_tables, true_weights

from groundstation.believed import Observed
from groundstation.mission import load_mission
from groundstation.planner.drift_watch import DriftWatch

ROOT = Path(__file__).resolve().parents[3]
SPEC = load_mission(ROOT / "missions" / "paper_case_study.toml").game_spec()
IDS = SPEC.vehicle_ids
GOLDEN = json.loads((ROOT / "tests" / "golden" / "case_study_attack_all.json").read_text())
TRUTH = np.asarray(GOLDEN["runs"]["none"]["positions"][9], dtype=float)


def scans(watch, fixes, rounds, skip=(), seed=0):
    """``rounds`` scans of fresh tables measured at the truth, fixes as given; every finding."""
    rng = np.random.default_rng(seed)
    w = true_weights(TRUTH, TEAMS)
    found = []
    for _ in range(rounds):
        q = neighbour_tables(w, rng)
        observed = {v: Observed(tuple(fixes[i]), {IDS[j]: float(q[i, j]) for j in
                                                 np.flatnonzero(q[i] > 0)}, True)
                    for i, v in enumerate(IDS)}
        n = len(IDS)
        found += watch.scan(observed, fixes, q, np.ones((n, n), bool), np.zeros((n, n)), (),
                            skip=skip)
    return found


def test_a_fix_dragged_off_its_ranges_is_named_on_its_robot_alone():
    fixes = TRUTH.copy()
    liar = IDS.index("ugv3")
    fixes[liar] += (0.6, 0.0, 0.0)
    found = scans(DriftWatch(SPEC, NOISE), fixes, 12)
    assert found and {f.targets for f in found} == {("ugv3",)}, [f.text for f in found]
    # where its ranges put it: near the truth, not its fix
    assert np.linalg.norm(np.subtract(found[-1].estimate_enu_m, TRUTH[liar])) < 0.3


def test_a_robot_whose_ranges_put_it_at_its_fix_is_not_named_whatever_its_sum():
    watch = DriftWatch(SPEC, NOISE)
    watch.cusum.sums[IDS.index("ugv2")] = watch.cusum.cap  # raised by someone else's lie
    assert scans(watch, TRUTH.copy(), 1) == []


def test_a_liar_another_detector_found_puts_no_honest_neighbour_in_excess():
    fixes = TRUTH.copy()
    liar = IDS.index("ugv3")
    fixes[liar] += (1.0, 0.0, 0.0)  # as the per-scan detector finds it
    watch = DriftWatch(SPEC, NOISE)
    assert scans(watch, fixes, 20, skip={"ugv3"}) == []
    honest = np.arange(len(IDS)) != liar
    assert np.all(watch.cusum.sums[honest] < watch.cusum.h), watch.cusum.sums
