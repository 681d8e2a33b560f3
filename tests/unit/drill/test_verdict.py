"""A drill's verdict from what it recorded: ok, degraded, failed, and the exit code."""

from groundstation.drill.verdict import DEGRADED, OK, belief_divergence, drill_verdict

SLOTS = {"uav": [1, 3, 5], "ugv": [2, 4, 6]}
ALL = {"uav": [1, 3, 5], "ugv": [2, 4, 6]}


def judge(**kw):
    args = {"updates": 6, "played": [1, 2, 3, 4, 5, 6], "slots": SLOTS, "planned": ALL} | kw
    return drill_verdict(**args)


def test_a_drill_that_played_everything_is_ok_and_exits_0():
    v = judge()
    assert (v.verdict, v.reasons, v.exit_code) == ("ok", (), 0)
    assert v.line("case") == "drill case: verdict ok"


def test_a_team_that_never_planned_fails_the_drill():
    v = judge(planned={"uav": [1, 3, 5]})
    assert v.verdict == "failed" and v.exit_code == 1
    assert v.reasons == ("the ugv planner never planned (updates 2, 4, 6)",)


def test_updates_without_a_plan_degrade_it_and_are_named_as_ranges():
    v = judge(slots={"uav": [1, 3, 5, 7, 9], "ugv": [2]}, played=list(range(1, 10)),
              updates=9, planned={"uav": [1, 9], "ugv": [2]})
    assert v.verdict == "degraded" and v.exit_code == 1
    assert v.reasons == ("uav: updates 3, 5, 7 got no plan",)
    cont = drill_verdict(updates=4, played=[1, 2, 3, 4], slots={"uav": [1, 2, 3, 4]},
                         planned={"uav": [4]})
    assert cont.reasons == ("uav: updates 1-3 got no plan",)


def test_every_degradation_is_a_reason_and_failures_come_first():
    v = judge(late=["ugv"], restarts={"uav-planner": 1, "ugv-planner": 0},
              stale={"uav": [3, 5]}, lost={"ugv": ["ugv2", "ugv2"]},
              problems={"uav-planner": ["uav1: command 176 refused", "uav2: x"]},
              exits=["ugv-sim exited with code 3 at mission t 4.0 s"], played=[1, 2, 3])
    assert v.verdict == "failed"
    assert v.reasons == (
        "3 of 6 updates played",
        "ugv-sim exited with code 3 at mission t 4.0 s",
        "ugv planner not ready at mission time 0 (joined late)",
        "uav-planner restarted 1 time",
        "uav: stale picture of another team in updates 3, 5",
        "ugv: vehicles lost: ugv2",
        "uav-planner reported: uav1: command 176 refused (+1 more)")


def test_an_interrupted_drill_is_failed():
    v = judge(interrupted=True)
    assert v.verdict == "failed" and v.reasons[0] == "interrupted"


FLOOR = 0.01  # a relative noise floor of lambda_2, as a case-study drill measures it


def test_a_settled_belief_within_the_noise_agrees():
    truth = [1.0, 3.0, 5.0, 5.70, 5.72, 5.73]
    believed = [1.2, 2.6, 5.3, 5.78, 5.70, 5.74]  # moving early on; at the end within 1.4%
    assert belief_divergence(truth, believed, FLOOR) is None


def test_a_belief_far_from_the_truth_at_the_end_degrades_the_drill():
    truth = [1.0, 1.2, 0.9, 0.5, 0.2, 0.14]
    believed = [1.0, 1.3, 1.4, 1.5, 1.6, 1.6]  # a lie the planners believed
    why = belief_divergence(truth, believed, FLOOR)
    assert why is not None and "believed 1.6000, true 0.1400" in why, why
    v = judge(diverged=why)
    assert v.verdict == DEGRADED and v.reasons == (why,)


def test_one_unsettled_update_at_the_end_is_not_a_divergence():
    # the median of the last three: one update still moving does not flip the verdict
    assert belief_divergence([5.7, 5.7, 5.7], [5.7, 5.71, 5.0], FLOOR) is None
    assert belief_divergence([5.7, 5.7, 5.7], [5.7, 5.0, 5.0], FLOOR) is not None


def test_updates_without_a_belief_are_skipped():
    assert belief_divergence([5.7, 5.7], [None, None], FLOOR) is None
    assert belief_divergence([5.7, 5.7, 2.0], [5.7, 5.7, None], FLOOR) is None


def test_an_honest_robot_blamed_and_every_security_event_are_reasons():
    v = judge(blamed=["the ugv planner blamed ugv3 (spoofing, update 7)"],
                      security={"drill": {"refused_payloads": 2, "dropped_payloads": 0},
                                "uav-sim": {"unsigned": 0}, "uav-planner": {"reflected": 1}})
    assert v.verdict == DEGRADED
    assert v.reasons == ("the ugv planner blamed ugv3 (spoofing, update 7)",
                         "security events at drill: refused payloads 2",
                         "security events at uav-planner: reflected 1")
    assert judge(security={"drill": {"refused_payloads": 0}}).verdict == OK


def test_a_divergence_that_ended_with_both_at_zero_names_an_update_that_disagrees():
    # the victim dragged out of range: TRUE falls to 0 while the planners still believe a
    # network, then both are 0; the median of the last three still disagrees
    truth = [5.5, 2.2, 0.66, 0.25, 0.02, 0.0]
    believed = [5.5, 5.0, 4.0, 3.0, 0.5, 0.0]
    why = belief_divergence(truth, believed, FLOOR)
    assert why is not None and "believed 3.0000, true 0.2500 2 updates before the last" in why, why
