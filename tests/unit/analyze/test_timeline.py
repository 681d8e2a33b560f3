"""timeline: resampling, lambda_2 over time and events, on synthetic logs whose expected
values are worked out here from the definitions (own law, own Laplacians)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.analyze.events import EVENT_KINDS, events
from groundstation.analyze.logdata import Damage, LogData, LoggedAlert, VehicleLog
from groundstation.analyze.timeline import (
    lambda2_measured,
    lambda2_positions,
    resample,
    summary,
    truth_vs_belief,
)
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.spoof_detection import detect_spoofing

SAME = (1.0, 3.0, 5.0)  # rho1, rho2, alpha of the paper case study
CROSS = (1.5, 5.0, 4.0)
LINKS = LinkModel(LinkParams(*SAME), LinkParams(*CROSS))
STEP = 0.5  # the grid step at the default 2 Hz


def law(d: float, rho1: float, rho2: float, alpha: float) -> float:
    """The paper's link law, written out again."""
    if d < rho1:
        return 1.0
    return math.exp(-alpha * (d - rho1) / (rho2 - rho1)) if d <= rho2 else 0.0


def lam2(w: np.ndarray) -> float:
    """Second-smallest eigenvalue of the Laplacian of a symmetric adjacency."""
    lap = np.diag(w.sum(axis=1)) - w
    return float(np.linalg.eigvalsh(lap)[1])


def vlog(v, t, pos, table_t=(), tables=(), team="a", **kw) -> VehicleLog:
    t = np.asarray(t, dtype=float)
    pos = np.broadcast_to(np.asarray(pos, dtype=float), (t.size, 3)).copy()
    return VehicleLog(v, team, t, pos, np.asarray(table_t, dtype=float), tuple(tables),
                      source=f"{v}.tlog", **kw)


def static_network(spots: dict[str, tuple[float, float]], t_end: float = 10.0,
                   silence=lambda t, rx, tx: False, offset=lambda t, v: (0.0, 0.0)) -> LogData:
    """Same-team robots at fixed spots, fixes and tables every 0.5 s, each hearing every other
    at the law's weight of their true distance unless ``silence(t, rx, tx)``; the fix of v at
    t is its spot plus ``offset(t, v)``."""
    times = np.arange(0.0, t_end + 1e-9, 0.5)
    out = {}
    for v, (x, y) in spots.items():
        pos = [(x + offset(t, v)[0], y + offset(t, v)[1], 0.0) for t in times]
        tables = []
        for t in times:
            row = {}
            for u, (ux, uy) in spots.items():
                q = law(math.hypot(ux - x, uy - y), *SAME)
                if u != v and q > 0 and not silence(t, v, u):
                    row[u] = q
            tables.append(row)
        out[v] = vlog(v, times, pos, times, tables)
    return LogData("mission", out)


def grid_of(data: LogData, **kw):
    ids = tuple(data.vehicles)
    return resample(data, ids, np.zeros(len(ids), dtype=int), **kw)


def kinds(evs, *which):
    return [(e.kind, e.t_s, e.vehicles) for e in evs if e.kind in which]


# --- resampling ----------------------------------------------------------------------------

def test_resample_holds_the_latest_fix_loses_it_after_3_s_and_keeps_absent_vehicles_absent():
    a_t = [0.0, 1.0, 2.0, 10.0]
    a_x = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (5, 0, 0)]
    a = VehicleLog("A", "a", np.array(a_t), np.array(a_x, dtype=float),
                   np.array([0.2, 1.2]), ({"B": 0.5}, {"B": 0.7, "ghost": 0.1, "nobody": 0.9}))
    b = vlog("B", np.arange(0.0, 10.5, 1.0), (0, 1, 0))
    grid = resample(LogData("mission", {"A": a, "B": b}), ("A", "B", "ghost"),
                    np.array([0, 0, 1]))
    assert np.allclose(grid.t_s, np.arange(21) * 0.5)
    for k, t in enumerate(grid.t_s):
        before = [i for i, ft in enumerate(a_t) if ft <= t]
        fresh = before and t - a_t[before[-1]] <= 3.0
        assert grid.present[0, k] == bool(fresh)
        if fresh:
            assert np.allclose(grid.positions_enu_m[0, k], a_x[before[-1]])
        else:
            assert np.isnan(grid.positions_enu_m[0, k]).all()
        expect = ([0, 0.5, 0] if 0.2 <= t <= 3.2 else [np.nan] * 3) if t < 1.2 else (
            [0, 0.7, 0.1] if t <= 4.2 else [np.nan] * 3)
        assert np.allclose(grid.quality[k, 0], expect, equal_nan=True)
    assert not grid.present[0, 11] and grid.present[0, 10]  # 5.5 s: 3.5 s old; 5.0 s: 3 s old
    assert grid.present[1].all() and not grid.present[2].any()
    assert np.isnan(grid.positions_enu_m[2]).all() and np.isnan(grid.quality[:, 1:]).all()
    assert grid.has_tables.tolist() == [True, False, False]


def test_resample_uses_the_given_bounds_and_rate():
    data = LogData("unix", {"A": vlog("A", [100.0, 200.0], (0, 0, 0))})
    grid = resample(data, ("A",), np.array([0]), rate_hz=4.0, t_start=150.0, t_end=151.0)
    assert np.allclose(grid.t_s, [150.0, 150.25, 150.5, 150.75, 151.0])
    assert not grid.present.any()  # the fix at 100 s is 50 s old


def test_resample_names_the_file_and_the_reason_for_bad_input():
    bad = VehicleLog("A", "a", np.array([0.0, 1.0, 2.0]), np.zeros((2, 3)), source="a.tlog")
    with pytest.raises(ValueError, match=r"a\.tlog: A has 3 fix times"):
        resample(LogData("mission", {"A": bad}), ("A",), np.array([0]))
    good = LogData("mission", {"A": vlog("A", [0.0, 1.0], (0, 0, 0))})
    with pytest.raises(ValueError, match="rate_hz"):
        resample(good, ("A",), np.array([0]), rate_hz=0.0)
    with pytest.raises(ValueError, match="no fix"):
        resample(LogData("mission"), ("A",), np.array([0]))
    with pytest.raises(ValueError, match="steps"):
        resample(good, ("A",), np.array([0]), t_start=0.0, t_end=1e9)


# --- lambda_2 ------------------------------------------------------------------------------

def test_lambda2_from_positions_drops_a_lost_vehicle_and_is_nan_below_two():
    spots = {"A": (0.0, 0.0), "B": (2.0, 0.0), "C": (2.0, 2.5)}
    both = np.arange(0.0, 10.01, 0.5)
    c_t = [t for t in np.arange(0.0, 10.01, 1.0) if t <= 2.0 or t >= 8.0]
    data = LogData("mission", {
        "A": vlog("A", both, (*spots["A"], 0)), "B": vlog("B", both, (*spots["B"], 0)),
        "C": vlog("C", c_t, (*spots["C"], 0), team="b")})
    grid = resample(data, ("A", "B", "C"), np.array([0, 0, 1]), t_end=14.0)
    w_ab = law(2.0, *SAME)
    w_bc, w_ac = law(2.5, *CROSS), law(math.hypot(2.0, 2.5), *CROSS)
    tri = lam2(np.array([[0, w_ab, w_ac], [w_ab, 0, w_bc], [w_ac, w_bc, 0]]))
    got = lambda2_positions(grid, LINKS)
    for k, t in enumerate(grid.t_s):
        if t > 13.0:  # A and B last heard at 10 s, C too
            assert np.isnan(got[k])
        elif 5.0 < t < 8.0:  # C lost (last fix 2 s): A-B alone, 2 w
            assert got[k] == pytest.approx(2 * w_ab)
        else:
            assert got[k] == pytest.approx(tri)
    assert got[grid.t_s.tolist().index(6.0)] == pytest.approx(2 * w_ab)


def test_lambda2_measured_averages_both_directions_and_needs_every_present_table():
    spots = {"A": (0.0, 0.0), "B": (2.0, 0.0), "C": (4.0, 0.0)}
    times = np.arange(0.0, 7.01, 0.5)
    rows = {"A": {"B": 0.8}, "B": {"A": 0.6, "C": 0.5}, "C": {"B": 0.3}}
    logs = {}
    for v, (x, y) in spots.items():
        tt = times if v != "C" else times[times <= 2.0]
        logs[v] = vlog(v, times, (x, y, 0), tt, [rows[v]] * tt.size)
    grid = grid_of(LogData("mission", logs))
    w = np.array([[0, 0.7, 0], [0.7, 0, 0.4], [0, 0.4, 0]])
    got = lambda2_measured(grid)
    for k, t in enumerate(grid.t_s):
        if t <= 5.0:  # C's last table (2 s) is in force for 3 s
            assert got[k] == pytest.approx(lam2(w))
        else:
            assert np.isnan(got[k])


def test_a_log_without_tables_has_no_measured_lambda2_and_no_link_events():
    data = LogData("mission", {v: vlog(v, np.arange(0.0, 5.01, 0.5), (x, 0, 0))
                               for v, x in (("A", 0.0), ("B", 2.0), ("C", 4.0), ("D", 1.0))})
    grid = grid_of(data)
    assert np.isnan(lambda2_measured(grid)).all()
    assert np.isfinite(lambda2_positions(grid, LINKS)).all()
    assert events(grid, data, LINKS) == []


# --- events --------------------------------------------------------------------------------

TRIANGLE = {"A": (0.0, 0.0), "B": (2.0, 0.0), "C": (1.0, 1.5)}
DIAMOND = {**TRIANGLE, "D": (1.0, -1.5)}


def test_a_link_silent_both_ways_for_3_s_is_lost_and_back_and_one_step_is_nothing():
    def silence(t, rx, tx):
        return {rx, tx} == {"A", "B"} and (3.0 <= t < 6.0 or t == 8.0)

    assert law(2.0, *SAME) > 3 * 0.02  # the A-B link is predicted above the noise
    data = static_network(TRIANGLE, silence=silence)
    evs = events(grid_of(data), data, LINKS, quality_noise=0.02, hold_steps=2,
                 link_min_weight=0.0)
    weak = events(grid_of(data), data, LINKS, quality_noise=0.02, hold_steps=2,
                  link_min_weight=law(2.0, *SAME) + 0.01)
    assert weak == []  # a link weaker than link_min_weight may fade: no event
    assert [(e.kind, e.vehicles) for e in evs] == [("link_lost", ("A", "B")),
                                                   ("link_back", ("A", "B"))]
    assert abs(evs[0].t_s - 3.0) <= STEP and abs(evs[1].t_s - 6.0) <= STEP
    assert "heard again" in evs[1].detail


def test_a_link_silent_in_one_table_only_is_not_lost():
    data = static_network(TRIANGLE, silence=lambda t, rx, tx: rx == "A" and tx == "B")
    assert events(grid_of(data), data, LINKS) == []


def test_a_node_silent_both_ways_is_isolated_not_a_set_of_lost_links():
    data = static_network(DIAMOND, silence=lambda t, rx, tx: "C" in (rx, tx) and 3.0 <= t < 6.0)
    evs = events(grid_of(data), data, LINKS)
    assert [(e.kind, e.vehicles) for e in evs] == [("node_isolated", ("C",)),
                                                   ("node_back", ("C",))]
    assert abs(evs[0].t_s - 3.0) <= STEP and abs(evs[1].t_s - 6.0) <= STEP


def test_a_fix_1_5_m_off_its_ranges_is_suspected_and_no_neighbour_is():
    star = {"E": (0.0, 0.0), "A": (1.8, 0.0), "B": (-1.8, 0.0), "C": (0.0, 1.8),
            "D": (0.0, -1.8)}

    def offset(t, v):
        return (1.5, 0.0) if v == "E" and 2.0 <= t < 6.0 else (0.0, 0.0)

    data = static_network(star, offset=offset)
    evs = events(grid_of(data), data, LINKS)
    spoofs = kinds(evs, "spoof_suspected", "spoof_cleared")
    assert [(k, v) for k, _, v in spoofs] == [("spoof_suspected", ("E",)),
                                             ("spoof_cleared", ("E",))]
    assert abs(spoofs[0][1] - 2.0) <= STEP and abs(spoofs[1][1] - 6.0) <= STEP
    assert "4 ranges" in next(e.detail for e in evs if e.kind == "spoof_suspected")
    assert not kinds(evs, "link_lost", "node_isolated")


def test_tables_older_than_the_fixes_of_a_moving_robot_raise_no_spoof():
    star = {"E": (0.0, 0.0), "A": (1.8, 0.0), "B": (-1.8, 0.0), "C": (0.0, 1.8),
            "D": (0.0, -1.8)}
    fix_t = np.arange(0.0, 6.01, 0.1)
    e_x = np.sin(2 * np.pi * fix_t / 4.0)  # E swings +-1 m along x, 1.6 m/s at most
    table_t = np.arange(0.0, 6.01, 1.0)  # tables at 1 Hz: up to a second old
    logs = {}
    for v, (x, y) in star.items():
        xs = x + (e_x if v == "E" else 0 * fix_t)
        rows = []
        for tt in table_t:
            ex = 0.8 * np.sin(2 * np.pi * tt / 4.0)
            here = {u: (ux + (ex if u == "E" else 0.0), uy) for u, (ux, uy) in star.items()}
            rows.append({u: law(math.hypot(p[0] - here[v][0], p[1] - here[v][1]), *SAME)
                         for u, p in here.items() if u != v})
        logs[v] = VehicleLog(v, "a", fix_t, np.stack([xs, 0 * fix_t + y, 0 * fix_t], axis=1),
                             table_t, tuple(rows))
    data = LogData("mission", logs)
    grid = grid_of(data)
    # without allowing for the motion, the model's detector would call E a liar half a
    # second after each table
    k = grid.t_s.tolist().index(0.5)
    flagged = detect_spoofing(grid.positions_enu_m[:, k], grid.quality[k], np.zeros(5), LINKS,
                              0.02)
    assert [grid.vehicle_ids[sv.index] for sv in flagged] == ["E"]
    assert not kinds(events(grid, data, LINKS, hold_steps=1), "spoof_suspected")


def test_vehicles_lost_and_back_modes_notes_alerts_adversary_and_damage_are_carried():
    times = np.arange(0.0, 10.01, 0.5)
    a = vlog("A", times, (0, 0, 0), modes=((0.0, "hold"), (2.0, "offboard"), (2.5, "offboard")),
             notes=((3.0, "failsafe", "C2 lost: hold"), (3.0, "statustext", "C2 lost: hold"),
                    (4.0, "armed", "armed"),
                    (4.5, "statustext", "Takeoff\ndetected"), (5.0, "signing_rejected", "x3")))
    b = vlog("B", [t for t in times if not 4.0 < t < 8.0], (1, 0, 0))
    data = LogData(
        "mission", {"A": a, "B": b},
        alerts=(LoggedAlert("uav", 6.0, 3, "spoofing", ("B",), True, "B's fix is off"),
                LoggedAlert("uav", 99.0, 9, "spoofing", ("B",), False, "after the logs")),
        adversary=((1.0, "jam", ("A", "B"), True), (7.0, "jam", ("A", "B"), False)),
        damage=(Damage("a.tlog", 4096, 123, "bad CRC"),))
    evs = events(grid_of(data), data, LINKS)
    got = [(e.kind, e.t_s, e.vehicles, e.detail) for e in evs]
    assert ("mode", 2.0, ("A",), "hold -> offboard") in got
    assert [e.detail for e in evs if e.kind == "mode"] == ["starts in hold", "hold -> offboard"]
    assert ("failsafe", 3.0, ("A",), "C2 lost: hold") in got
    assert ("statustext", 3.0, ("A",), "C2 lost: hold") not in got  # told once, as a failsafe
    assert ("armed", 4.0, ("A",), "armed") in got
    assert ("statustext", 4.5, ("A",), "Takeoff detected") in got
    assert ("note", 5.0, ("A",), "signing_rejected: x3") in got
    alerts = [e for e in evs if e.kind == "alert"]
    assert len(alerts) == 1 and alerts[0].vehicles == ("B",) and alerts[0].t_s == 6.0
    assert "spoofing" in alerts[0].detail and "raised" in alerts[0].detail
    assert [(e.t_s, e.detail) for e in evs if e.kind == "adversary"] == [
        (1.0, "jam started"), (7.0, "jam stopped")]
    damage = [e for e in evs if e.kind == "damage"]
    assert len(damage) == 1 and damage[0].vehicles == ()
    assert "bad CRC" in damage[0].detail and "123 bytes" in damage[0].detail
    # B's last fix before the gap is 4.0 s: absent from 7.5 s (3.5 s old), back at 8.0 s
    assert kinds(evs, "vehicle_lost", "vehicle_back") == [
        ("vehicle_lost", 7.5, ("B",)), ("vehicle_back", 8.0, ("B",))]
    assert [e.t_s for e in evs] == sorted(e.t_s for e in evs)
    assert {e.kind for e in evs} <= set(EVENT_KINDS)
    assert all("\n" not in e.detail for e in evs)


# --- summary, truth against belief ---------------------------------------------------------

def test_summary_counts_samples_path_length_time_lost_and_neighbours():
    a_t = [0.0, 1.0, 2.0, 10.0]
    a_x = np.array([(0, 0, 0), (1, 0, 0), (2, 0, 0), (2, 3, 0)], dtype=float)
    a = VehicleLog("A", "uav", np.array(a_t), a_x, np.array([0.0, 1.0]),
                   ({"B": 0.5}, {"B": 0.6, "C": 0.4}))
    b = vlog("B", np.arange(0.0, 10.01, 1.0), (0, 1, 0), team="ugv")
    data = LogData("mission", {"A": a, "B": b})
    s = summary(resample(data, ("A", "B", "C"), np.array([0, 1, 1])), data)
    assert s["A"]["team"] == "uav" and s["B"]["team"] == "ugv"
    assert s["A"]["first_t_s"] == 0.0 and s["A"]["last_t_s"] == 10.0 and s["A"]["samples"] == 4
    assert s["A"]["distance_m"] == pytest.approx(1 + 1 + 3)
    jitter = np.random.default_rng(0).normal(0.0, 0.02, (600, 3))  # RTK noise at rest
    c = VehicleLog("C", "ugv", np.arange(600) * 0.1, jitter)
    still = LogData("mission", {"C": c})
    assert summary(resample(still, ("C",), np.array([0])), still)["C"]["distance_m"] < 0.5
    assert s["A"]["time_lost_s"] == pytest.approx(9 * 0.5)  # absent 5.5 .. 9.5 s
    # tables in force at 0 .. 4 s: 0.0 and 0.5 hear one, 1.0 .. 4.0 (7 steps) hear two
    assert s["A"]["mean_neighbours"] == pytest.approx((2 * 1 + 7 * 2) / 9)
    assert s["A"]["has_tables"] and not s["B"]["has_tables"]
    assert s["B"]["mean_neighbours"] is None and s["B"]["time_lost_s"] == 0.0
    assert s["C"]["samples"] == 0 and s["C"]["first_t_s"] is None


def test_truth_vs_belief_compares_lambda2_and_errors_on_the_same_grid():
    t = np.arange(0.0, 4.01, 0.5)
    truth = LogData("mission", {"A": vlog("A", t, (0, 0, 0)), "B": vlog("B", t, (2, 0, 0))})
    belief = LogData("mission", {"A": vlog("A", t, (0.3, 0.4, 0)), "B": vlog("B", t, (2, 0, 0))})
    gt, gb = grid_of(truth), grid_of(belief)
    tb = truth_vs_belief(gt, gb, LINKS)
    assert np.allclose(tb["lambda2_truth"], 2 * law(2.0, *SAME))
    assert np.allclose(tb["lambda2_belief"], 2 * law(math.hypot(1.7, 0.4), *SAME))
    assert tb["rms_error_m"] == pytest.approx({"A": 0.5, "B": 0.0})
    with pytest.raises(ValueError, match="different grids"):
        truth_vs_belief(grid_of(truth, t_end=3.0), gb, LINKS)
