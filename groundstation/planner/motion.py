"""How far each pair of vehicles may have moved between a neighbour table and the fixes it
is checked against, and which tables are being refreshed (no I/O): the slack the
detectors of :mod:`groundstation.planner.defence` widen their intervals by."""

from __future__ import annotations

import bisect
import threading
from collections.abc import Mapping

import numpy as np

from groundstation.believed import Observed

#: Mission seconds of delay between a table and a fix that no timestamp shows, on an idle
#: host (a beacon in a table is up to 0.2 s old).
PAIR_LAG_S = 0.2
#: Mission seconds over which a vehicle's speed is taken from its reports.
SPEED_WINDOW_S = 0.5
#: Mission seconds a noisy table may stay unchanged before it counts as not refreshed.
REFRESH_S = 1.0


class Motion:
    """How far each pair may have moved between a neighbour table and the fixes it is
    checked against, and which tables are being refreshed.

    A table is taken as measured when its content last changed (``tau_i``; noisy radios change
    every table). Row i's table is checked against the latest fixes, so the pair (i, j) gets
    ``slack = d_i + d_j + m_i + m_j``: ``d_w`` how far w moved since ``tau_i`` (by its fixes,
    and where it reports a velocity, the planner's own vehicles, the smaller of that and how
    far its velocity moved it), and ``m_w = speed_w * (age_w + lag_s)`` how far it may be from
    its report (``age_w`` how old the report is; ``lag_s`` the delays nobody measured: queues
    on a busy host, the table's own trip). A noisy table unchanged for ``refresh_s`` is not
    being refreshed (a lost datagram, C2 trouble) and is no evidence; an empty table (a robot
    that hears no one) has no noise to change and counts as taken now; noise-free tables
    change only with motion and always count (``noisy`` False). Mission seconds.
    Thread-safe.
    """

    def __init__(self, ids: tuple[str, ...], lag_s: float = PAIR_LAG_S,
                 refresh_s: float = REFRESH_S, noisy: bool = True) -> None:
        self.ids, self.lag_s, self.refresh_s, self.noisy = tuple(ids), lag_s, refresh_s, noisy
        self.keep_s = refresh_s + SPEED_WINDOW_S
        self.lock = threading.Lock()
        self.track: dict[str, tuple[list[float], list[np.ndarray]]] = {v: ([], []) for v in ids}
        self.table: dict[str, tuple[dict[str, float], float]] = {}  # content and its arrival
        self.velocity: dict[str, np.ndarray] = {}  # the latest INS velocity, where reported

    def _moved_to(self, v: str, o: Observed, t_s: float) -> np.ndarray:
        """``v``'s next track sample, (2, 3): its fix, and where its reported velocity (the
        planner's own vehicles, from their inertial navigation) moved it since the last
        sample (without one: its fix again). A pair's slack takes the smaller motion of the
        two: a lie that moves the fix fast while the body stays, or a body that leaves a fix
        stuck by the lie, must not widen its own tolerance."""
        fix = np.array(o.position_enu_m, dtype=float)
        times, points = self.track[v]
        vel = o.velocity_enu_m_s
        if vel is None or not times:
            self.velocity.pop(v, None)
            return np.stack([fix, fix])
        now = np.array(vel, dtype=float)
        before = self.velocity.get(v, now)
        self.velocity[v] = now
        return np.stack([fix, points[-1][1] + 0.5 * (before + now) * max(t_s - times[-1], 0.0)])

    def _at(self, v: str, t_s: float) -> np.ndarray:
        """``v``'s report in force at ``t_s`` (the oldest kept if ``t_s`` is older)."""
        h = self.track[v]
        k = bisect.bisect_right(h[0], t_s) - 1
        return h[1][max(k, 0)]

    def update(self, observed: Mapping[str, Observed],
               t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Note the observations at mission time ``t_s``; returns ``known`` (n, n), whether
        row i's table is evidence, and ``slack_m`` (n, n), metres per pair (row: table)."""
        n = len(self.ids)
        fresh = np.zeros(n, dtype=bool)
        seen = np.zeros(n, dtype=bool)
        tau = np.zeros(n)
        margin = np.zeros(n)
        here = np.zeros((n, 2, 3))  # per vehicle: fix, and dead-reckoned by its velocity
        with self.lock:
            for i, v in enumerate(self.ids):
                o = observed.get(v)
                if o is None:
                    continue
                seen[i] = True
                times, points = self.track[v]
                here[i] = self._moved_to(v, o, t_s)
                times.append(t_s)
                points.append(here[i].copy())
                drop = bisect.bisect_right(times, t_s - self.keep_s) - 1
                if drop > 0:  # keep one sample at or before the window's start
                    del times[:drop], points[:drop]
                speed = float(np.linalg.norm(here[i] - self._at(v, t_s - SPEED_WINDOW_S),
                                             axis=1).min())
                margin[i] = speed / SPEED_WINDOW_S * (max(o.age_s, 0.0) + self.lag_s)
                table = dict(o.neighbours)
                if v not in self.table or self.table[v][0] != table or not table:
                    self.table[v] = (table, t_s)  # an empty table has no noise to change:
                tau[i] = self.table[v][1]  # "hears no one" is about now, as fresh as its fix
                fresh[i] = not self.noisy or t_s - tau[i] <= self.refresh_s
            rows = np.flatnonzero(seen)
            moved = np.zeros((n, n))  # moved[i, w]: how far w moved since row i's table
            for w in rows:  # w's reports in force at every row's tau (as _at), at once
                times, points = self.track[self.ids[w]]
                at = np.maximum(np.searchsorted(times, tau[rows], side="right") - 1, 0)
                moved[rows, w] = np.linalg.norm(here[w] - np.asarray(points)[at], axis=2).min(1)
        slack = np.diag(moved)[:, None] + moved + margin[:, None] + margin[None, :]
        slack[~seen, :] = 0.0
        slack[:, ~seen] = 0.0
        np.fill_diagonal(slack, 0.0)
        known = np.repeat(fresh[:, None], n, axis=1)
        np.fill_diagonal(known, False)
        return known, slack
