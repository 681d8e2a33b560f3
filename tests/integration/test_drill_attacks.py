"""Drills under attack: the adversary as processes, caught by the planners, scored against truth.

Jamming, flooding and a drag spoof are read from the attack sequence (conftest.attack_sequence,
drill_helpers.SEQUENCE: the case study at speedup 3, each worst-case once the network has
formed, 3 updates of jamming, 3 of flooding, the drag from update 16 to the end; analyze's
tests and the credential test read the same run). The hold spoof plays its own drill: the
case study for 8 updates at speedup 2 (the spoofer reacts to a plan within a fraction of a
mission second even on a busy host) with the insider's spoofer from update 3 for 5, so that
the victim's team plans it twice while the network is still forming (a hold spoof is seen
only once the lie and the body have parted by more than the radio noise resolves, about
0.55 m: one plan may move the victim less).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from drill_helpers import SEQUENCE, Drill, descendants_alive, sequence_row
from drill_oracle import case_study

#: Drills run one at a time (one xdist worker): each is five or six processes on 2 cores.
pytestmark = [pytest.mark.integration, pytest.mark.drill, pytest.mark.xdist_group("drills")]

CASE = case_study()
SPEEDUP, UPDATES = "2", 8  # the hold spoof's own drill
ALERT = {"gps": "spoofing", "jam": "jamming", "dos": "flooding"}
#: How far a frozen (hold-spoofed) body may creep while the spoofer catches up with a plan.
FROZEN_M = 0.5
#: A hold spoof whose lie (planned setpoint against the TRUE body) exceeds this is always seen,
#: where the victim's radios can range it: at least 3 of its links on the law's slope (weight
#: 0.1-0.85; a fainter one is lost in the 0.02 noise, a stronger one saturates within it).
SEEN_LIE_M = 1.2
SLOPED = (0.1, 0.85)
MIN_SLOPED = 3


@pytest.fixture
def attacked(tmp_path):
    started: list[Drill] = []

    def start(kind: str, start: int, duration: int, *extra: str) -> Drill:
        d = Drill(tmp_path / kind, UPDATES, "--speedup", SPEEDUP, "--attack", kind,
                  "--attack-start", str(start), "--attack-duration", str(duration), *extra)
        started.append(d)
        return d

    yield start
    for d in started:
        d.kill()


def played(doc: dict, start: int, duration: int) -> dict:
    """The one attack row; ``duration`` 0: until the end (no end update)."""
    (row,) = doc["attacks"]
    end = start + duration - 1 if duration else None
    assert (row["start_update"], row["end_update"]) == (start, end), row
    return row


def in_force(k: int) -> list[tuple[str, int, int]]:
    """The attacks of the sequence in force at update ``k``."""
    return [(kind, start, n) for kind, start, n in SEQUENCE if start <= k and (not n or k < start + n)]


def assert_verdict_names_only_the_drag(code: int, doc: dict) -> None:
    """The sequence ends under a drag spoof: its body is dragged on while its team plans it
    where the radios put it at the alert, so whether TRUE and BELIEVED have parted by the
    end depends on how far the drag took it (the rule: tests/unit/drill/test_verdict.py);
    the verdict may say that, and nothing else, and the exit code follows it."""
    reasons = doc["verdict_reasons"]
    assert all(r.startswith("TRUE and BELIEVED lambda_2 disagree") for r in reasons), reasons
    assert code == (0 if doc["verdict"] == "ok" else 1) and doc["verdict"] in ("ok", "degraded")


@pytest.mark.parametrize("kind", ["jam", "dos"])
def test_jamming_and_flooding_are_played_detected_and_counted_as_simulate_counts_them(
        attack_sequence, kind):
    d = attack_sequence
    doc = d.results()
    assert_verdict_names_only_the_drag(d.code, doc)
    assert descendants_alive(d.out) == []
    row = sequence_row(doc, kind)
    start, duration = row["start_update"], row["end_update"] - row["start_update"] + 1
    # the planners saw it from their radios alone while it lasted (on an idle machine within
    # 1-2 updates of its start: benchmarks/drill_attacks.py)
    assert row["detected_as"] == ALERT[kind], doc["alerts"]
    assert start <= row["detected_update"] <= start + duration, doc["alerts"]
    assert doc["false_alarms"] == 0, doc["alerts"]
    assert "ALERT " in d.text and ALERT[kind] in d.text
    rows = {a["kind"]: a for a in doc["attacks"]}
    for u in doc["updates"]:
        now = in_force(u["k"])
        assert u["attacks"] == [{"kind": a, "target": rows[a]["target"]} for a, _, _ in now], u
        x = np.array(u["positions"])
        # TRUE lambda_2 counts what the adversary really did, like simulate: a jammed link
        # weighs nothing, a flooded robot is not in the network (independent oracle)
        cut = (tuple(rows["jam"]["target"]),) if any(a == "jam" for a, _, _ in now) else ()
        removed = (rows["dos"]["target"],) if any(a == "dos" for a, _, _ in now) else ()
        assert u["lambda2"] == pytest.approx(CASE.lambda2(x, removed=removed, cut=cut), rel=1e-6)
    # simulate's prediction of the same attack, played over every update; the drill against
    # simulate's calm game (the sequence ends under the drag, which may take its victim out
    # of range: 0 is a true value then)
    assert row["predicted"]["final"] > 0, row
    assert len(row["predicted"]["lambda2"]) == len(doc["updates"]) + 1, row
    assert 0.0 <= row["final_fraction"] < 1.5, row
    (analysis,) = [a for a in doc["attack_analysis"] if a["kind"] == kind]
    assert analysis["target"] == row["target"]


def test_a_hold_spoof_freezes_its_victim_and_is_caught_from_the_radios(attacked):
    # updates 3-7: the victim's team plans it at 4 and 6, and the lie of the second plan
    # lasts 3.5 mission s; ending at 6, it lasted under 2 s, of which the detector spends
    # the jump's settling (SPEED_WINDOW_S) and the confirmation (CONFIRM_S + lag): a race
    # it lost in two of three idle runs
    start, duration = 3, 5
    # --insider: the paper's frozen robot needs a spoofer that reads the victim's plans on
    # picture/*/plan; a secured drill hands the adversary role none of the picture, and hold
    # falls back to the capture point, which the planner's next plan drives the body away
    # from (docs/adversary.md, docs/security.md). The insider's bundle reads the plans, in a
    # drill secured all the same
    d = attacked("gps", start, duration, "--insider")
    code, out = d.wait()
    assert code == 0, out
    doc = d.results()
    row = played(doc, start, duration)
    victim = row["target"]
    i = CASE.vehicle_ids.index(victim)
    # the paper's frozen robot: while its receiver is captured the TRUE body stays put (the
    # first sample is 2 s after the capture: a robot caught moving has stopped; the window's
    # last sample is taken at its end, when the released robot may already drive off)
    # A new plan reaches the body over C2 at once and the spoofer through the picture a
    # little later: until its claim follows, the body starts towards the setpoint from rest,
    # covering a t^2 / 2 (a = max_accel_m_s2 = 2 m/s^2): 0.5 m for a reaction of 0.7 mission s
    # (0.35 wall s at speedup 2, on a busy 2-core host). A robot that follows its
    # plan moves up to max_step_m = 1 m per plan.
    window = [np.array(u["positions"][i]) for u in doc["updates"][start - 1:start + duration - 2]]
    for k, x in enumerate(window, start=start):
        assert np.linalg.norm(x - window[0]) < FROZEN_M, (k, window)
    # the lie: where its plans told it to go (its receiver claims it got there) against where
    # its body is; the radios can tell once that exceeds what the noise resolves (about
    # 0.55 m for 90% of cases at 0.02 noise, less well early in the formation, where links
    # are weak): a lie of SEEN_LIE_M must be caught, a smaller one may pass unseen, harmless
    team = victim.rstrip("0123456789")
    plans = [json.loads(line) for line in
             (d.out / team / f"plan_{team}.jsonl").read_text().splitlines()]
    lies, rangeable = [], []
    for p in plans:
        if victim in p["setpoints"] and start <= p["k"] < start + duration:
            truth = np.array(doc["updates"][p["k"] - 1]["positions"])
            lies.append(np.linalg.norm(np.subtract(p["setpoints"][victim], truth[i])))
            w = CASE.weights(truth)[i]
            rangeable.append(int(((w > SLOPED[0]) & (w < SLOPED[1])).sum()) >= MIN_SLOPED)
    # the victim's team plans it twice in the window, about 1 m each time (max_step_m), away
    # from where its body stays: by the second plan the lie is over SEEN_LIE_M and where
    # radios range it, so it is caught in every run, at the latest from that plan (a lie
    # caught at the first plan freezes the victim: the second plan leaves it out)
    assert row["detected_as"] == "spoofing", (victim, lies, rangeable, doc["alerts"])
    assert start <= row["detected_update"] <= start + duration, doc["alerts"]
    raised = [a for a in doc["alerts"] if a["kind"] == "spoofing" and a["active"]]
    assert raised, doc["alerts"]
    assert all(a["target"] == [victim] for a in raised), raised  # never an honest neighbour
    assert doc["false_alarms"] == 0, doc["alerts"]
    spoofer_log = (d.out / "logs" / "gps-spoofer1.log").read_text()
    assert f"spoof {victim} (hold)" in spoofer_log
    json.dumps(doc)  # the document stays JSON


def test_a_drag_spoof_is_caught_and_its_victim_frozen(attack_sequence):
    """The counterfeit walks away from the truth at 0.5 m/s and the victim's controller keeps
    its false fix on the plan: the body is dragged while the operator sees it in place,
    until the radios disagree by more than the noise resolves (about a second); from the
    alert on, its planner sends it nothing (it is frozen where the radios put it)."""
    d = attack_sequence
    doc = d.results()
    assert_verdict_names_only_the_drag(d.code, doc)
    row = sequence_row(doc, "gps")
    start, victim = row["start_update"], row["target"]
    assert doc["spoof_strategy"] == "drag"
    (log,) = (d.out / "logs").glob("gps-spoofer*.log")
    assert f"spoof {victim} (drag)" in log.read_text()
    assert row["detected_as"] == "spoofing", doc["alerts"]
    # caught within what the window of a 4-update spoof allows (benchmarks: 1-2 updates)
    assert start <= row["detected_update"] <= start + 4, doc["alerts"]
    raised = [a for a in doc["alerts"] if a["kind"] == "spoofing" and a["active"]]
    assert raised, doc["alerts"]
    assert all(a["target"] == [victim] for a in raised), raised  # never an honest neighbour
    assert doc["false_alarms"] == 0, doc["alerts"]
    # the spoof lasts to the end, so the alert does too, and every plan of the victim's
    # team after it leaves the victim out; its team plays every other update, and the
    # drill's last update comes 2 after the latest detection allowed
    assert not [a for a in doc["alerts"] if a["target"] == [victim] and not a["active"]
                and a["kind"] == "spoofing"]
    team = victim.rstrip("0123456789")
    plans = [json.loads(line) for line in
             (d.out / team / f"plan_{team}.jsonl").read_text().splitlines()]
    after = [p for p in plans if p["k"] > row["detected_update"]]
    assert after, (row["detected_update"], [p["k"] for p in plans])
    assert all(victim not in p["setpoints"] for p in after), after
    assert any(victim in p["setpoints"] for p in plans if p["k"] < start), plans  # before
