"""A fix that jumps as no vehicle moves: named at once, planned where the radios put it, and
believed again only once it agrees with them.

The vehicle flies bang-bang at the team's acceleration limit (the hardest motion for the
velocity sampled at two fixes to explain), integrated here in 1 ms steps; its radios report
the link law at the true distances. A counterfeit flips its fix 3 m north every other
second (a jitter), or holds it there.
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.believed import Observed
from groundstation.planner.alerts import CLEAR_S
from groundstation.planner.untrusted import JUMP_M, JUMP_WINDOW_S, Untrusted
from groundstation.transport.team_link import Track
from tests.unit.planner.test_planner_process import MISSION, START, law
from tests.unit.planner.test_plausible import BOUNDS

SPEC = MISSION.game_spec()
ACCEL = MISSION.team("uav").max_accel_m_s2
DT = 0.25  # mission s between two fixes (the planner's scans)
#: The others, where every link of uav1 is on the law's slope (what its ranges need).
OTHERS = {"uav2": (1.0, 1.5, 3.0), "ugv1": (0.0, -1.6, 0.0), "ugv2": (2.2, 1.0, 0.0)}


def body(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """uav1's position and velocity: east at +ACCEL for 1 s, -ACCEL for 2 s, +ACCEL for 1 s,
    again and again (its speed a triangle between -ACCEL and +ACCEL m/s)."""
    dt = 1e-3
    t = np.arange(0.0, t_s, dt)
    accel = np.where((t % 4.0 < 1.0) | (t % 4.0 >= 3.0), ACCEL, -ACCEL)
    v = np.concatenate([[0.0], np.cumsum(accel) * dt])
    x = float(np.sum(0.5 * (v[1:] + v[:-1])) * dt)
    return np.array(START["uav1"]) + [x, 0.0, 0.0], np.array([v[-1], 0.0, 0.0])


def track(fix, velocity, t_s: float, world: dict, extra: dict | None = None) -> Track:
    return Track("uav1", tuple(fix), tuple(velocity), law("uav1", world), "offboard", True,
                 1000.0 + t_s, {"time_s": t_s} | (extra or {}))


def observed(t_s: float, tracks: dict[str, Track], world: dict) -> dict[str, Observed]:
    obs = {v: Observed(tuple(p), law(v, world), True, 0.0) for v, p in world.items()}
    obs["uav1"] = Observed(tracks["uav1"].position_enu_m, tracks["uav1"].neighbours, True, 0.0)
    return obs


def fly(u: Untrusted, times, lie, extra=lambda t: {}) -> list[tuple[float, bool, Track]]:
    """Screen uav1 at ``times`` with its fix = body + ``lie(t)`` and ``extra(t)`` (what its
    ESTIMATOR_STATUS says); (t, lying, what is planned)."""
    out = []
    for t in times:
        p, v = body(t)
        world = dict(OTHERS, uav1=tuple(p))
        tracks, _ = u.screen({"uav1": track(p + lie(t), v, t, world, extra(t))}, t)
        u.merged(SPEC, observed(t, tracks, world), [], [], [], t)
        out.append((t, "uav1" in u.lying, tracks["uav1"]))
    return out


def test_an_honest_vehicle_at_its_limit_never_jumps():
    u = Untrusted(BOUNDS, ACCEL)
    # the fix at the largest spacing compared, and noise far above GNSS noise (0.1 m)
    rng = np.random.default_rng(0)
    times = np.arange(0.0, 3.0, JUMP_WINDOW_S)
    rows = fly(u, times, lambda t: rng.normal(0.0, 0.1, 3))
    assert not any(lying for _, lying, _ in rows) and u.jumped == set()


def test_a_jitter_is_named_at_its_first_jump_planned_still_and_kept_while_it_flips():
    u = Untrusted(BOUNDS, ACCEL)
    north = np.array([0.0, 3.0, 0.0])
    jitter = lambda t: north if t >= 1.0 and int(t) % 2 == 1 else np.zeros(3)  # noqa: E731
    rows = fly(u, np.arange(0.0, 6.0, DT), jitter)
    first = next(t for t, lying, _ in rows if lying)
    assert first == pytest.approx(1.0)  # the first fix of the lie
    assert all(lying for t, lying, _ in rows if t >= first)  # flipping back is a jump too
    planned = [tr.position_enu_m for t, _, tr in rows if t >= first]
    before = body(first - DT)[0]
    assert all(np.allclose(p, before) for p in planned)  # its last believable fix
    (finding,) = u.in_force()
    assert finding.text.startswith("uav1's fix jumped 3.0 m") and finding.evidence == {"jumped": 1.0}
    # where its ranges put it: the true body (exact law, 3 anchors), not the lie
    assert np.linalg.norm(np.array(finding.estimate_enu_m) - body(rows[-1][0])[0]) < 0.05


def test_a_lie_that_stays_after_its_jump_is_still_a_lie_and_the_truth_is_believed_again():
    u = Untrusted(BOUNDS, ACCEL)
    north = np.array([0.0, 3.0, 0.0])
    hold_until = 4.0
    rows = fly(u, np.arange(0.0, hold_until + CLEAR_S + 1.0, DT),
               lambda t: north if 1.0 <= t < hold_until else np.zeros(3))
    assert all(lying for t, lying, _ in rows if 1.0 <= t < hold_until + CLEAR_S)
    assert not rows[-1][1]  # its fix agreed with its ranges for CLEAR_S: believed again
    assert rows[-1][2].position_enu_m == pytest.approx(tuple(body(rows[-1][0])[0]))


def test_fixes_too_far_apart_are_not_compared():
    u = Untrusted(BOUNDS, ACCEL)
    gap = JUMP_WINDOW_S * 1.5
    rows = fly(u, [0.0, gap], lambda t: np.array([0.0, 3.0 * JUMP_M, 0.0]) * (t > 0))
    assert not any(lying for _, lying, _ in rows)


def test_a_fix_its_own_estimator_rejects_is_named_at_once_and_believed_only_after_the_flag():
    """A PX4-like vehicle whose innovation gate rejects its GNSS (ESTIMATOR_GPS_GLITCH) reports
    its dead-reckoned position, which agrees with its ranges: it is still named and frozen,
    because its estimator resets to the lie once it gives up rejecting it; believed again
    CLEAR_S after the flag drops."""
    u = Untrusted(BOUNDS, ACCEL)
    flag_until = 3.0
    glitch = lambda t: ({"gps_glitch": 1.0, "pos_horiz_ratio": 4.2}  # noqa: E731
                        if 1.0 <= t < flag_until else {"gps_glitch": 0.0, "pos_horiz_ratio": 0.3})
    rows = fly(u, np.arange(0.0, flag_until + CLEAR_S + 1.0, DT), lambda t: np.zeros(3), glitch)
    assert next(t for t, lying, _ in rows if lying) == pytest.approx(1.0)
    assert all(lying for t, lying, _ in rows if 1.0 <= t < flag_until + CLEAR_S)
    assert not rows[-1][1]
    u2 = Untrusted(BOUNDS, ACCEL)
    fly(u2, [0.0, DT], lambda t: np.zeros(3), lambda t: {"gps_glitch": float(t > 0), "pos_horiz_ratio": 4.2})
    (finding,) = u2.in_force()
    assert "rejected by its own estimator" in finding.text and "4.2" in finding.text
    # a vehicle that sends no estimator status (no --estimator) says nothing either way
    u3 = Untrusted(BOUNDS, ACCEL)
    assert not any(lying for _, lying, _ in fly(u3, np.arange(0.0, 2.0, DT), lambda t: np.zeros(3)))
