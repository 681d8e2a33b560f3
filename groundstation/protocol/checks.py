"""What every Zenoh receiver checks of a decoded payload before it believes it (pure).

The codec (:mod:`~groundstation.protocol.payload`) already refuses what is malformed: a
wrong type, a missing field, NaN or infinity, a link quality outside [0, 1]. What it lets
through can still lie: a body that speaks for another vehicle, team or source than its key
names (access control vouches for the key, never for the body), or a finite number no robot
of the mission can have (a position 1e200 m away, a speed of 1e6 m/s, a power of +90 dBm).
:func:`check` decides both for one ``(key, payload)`` pair and names the first field that
fails, in one short line without the value (a reason is a counter's key: the set of reasons
stays small whatever a peer sends). :class:`Refusals` counts refusals by reason and logs them
at WARNING, rate-limited.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from groundstation.protocol import keys
from groundstation.protocol.payload import PayloadError, decode, decode_any
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord, speaks_for
from groundstation.protocol.sim import AdversaryReport, Beacon, GnssSpoof, Jam, Truth
from groundstation.protocol.swarm import Command, EstimatorReport, Setpoint, VehicleState

log = logging.getLogger(__name__)

#: Metres beyond the mission's field (its start positions grown by every step the game allows)
#: that a position may lie: generous, far beyond anything a robot of the mission reaches.
MARGIN_M = 10_000.0
#: A speed above this multiple of the fastest team's max_speed_m_s is not believed.
SPEED_FACTOR = 10.0
#: Largest believable mission time, seconds (about 30 years), and its negative.
MAX_T_S = 1e9
#: Counterfeit GNSS power at the antenna, dBm: the sky is about -130 dBm; +30 dBm is a watt.
POWER_DBM = (-200.0, 30.0)
#: Most links or nodes one jamming order may name.
MAX_JAM_ENTRIES = 10_000
#: The largest believable horizontal dilution of precision (receivers say 99.99 for none).
MAX_HDOP = 1000.0
#: An innovation test ratio or accuracy (m) beyond this is no estimator's (MAVLink's are
#: floats; the UAV simulator clips its own at 1e6).
MAX_RATIO = 1e6
#: Largest believable GNSS altitude above (or below) the ellipsoid, metres.
MAX_ALT_M = 100_000.0
#: MAVLink GPS_FIX_TYPE values (0 no GPS .. 8 PPP).
FIX_TYPES = range(0, 9)


@dataclass(frozen=True)
class Box:
    """Where a payload may put a vehicle: ``low_m``/``high_m`` the corners of the box of
    believable positions (ENU m about the mission origin) and ``max_speed_m_s`` the fastest
    believable speed."""

    low_m: tuple[float, float, float]
    high_m: tuple[float, float, float]
    max_speed_m_s: float

    @classmethod
    def around(cls, points_enu_m: Iterable[Iterable[float]], *, reach_m: float = 0.0,
               max_speed_m_s: float, margin_m: float = MARGIN_M) -> Box:
        """The box around ``points_enu_m`` (a mission's start positions) grown by ``reach_m``
        (how far the game may move a robot) plus ``margin_m`` on every side.

        Parameters
        ----------
        points_enu_m : iterable of (x, y, z)
            Positions, ENU metres; at least one.
        reach_m : float
            How far the game may move a robot from its start, metres.
        max_speed_m_s : float
            The fastest believable speed, m/s.
        margin_m : float
            Extra metres on every side.

        Returns
        -------
        Box
        """
        pts = [tuple(float(c) for c in p) for p in points_enu_m]
        if not pts or any(len(p) != 3 for p in pts):
            raise ValueError("a box needs at least one [x, y, z] point")
        grow = float(reach_m) + float(margin_m)
        low = tuple(min(p[i] for p in pts) - grow for i in range(3))
        high = tuple(max(p[i] for p in pts) + grow for i in range(3))
        return cls(low, high, float(max_speed_m_s))  # type: ignore[arg-type]

    def holds(self, p: Iterable[float]) -> bool:
        """Whether position ``p`` (ENU m) is finite and inside the box."""
        p = tuple(p)
        return len(p) == 3 and all(_real(c) and lo <= c <= hi
                                   for c, lo, hi in zip(p, self.low_m, self.high_m, strict=True))

    def bounds_speed(self, v: Iterable[float]) -> bool:
        """Whether velocity ``v`` (ENU m/s) is finite and no faster than ``max_speed_m_s``."""
        v = tuple(v)
        return len(v) == 3 and all(_real(c) for c in v) and math.hypot(*v) <= self.max_speed_m_s


#: The box when no mission is at hand: 100 km about the origin, 10 km up or down, 1 km/s.
WORLD = Box((-1e5, -1e5, -1e4), (1e5, 1e5, 1e4), 1000.0)


def _real(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _time(x: Any) -> bool:
    return _real(x) and -MAX_T_S <= x <= MAX_T_S


def _opt_time(x: Any) -> bool:
    return x is None or _time(x)


def of_team(vehicle_id: str, team: str) -> bool:
    """Whether ``vehicle_id`` is a vehicle of ``team``: the team's name and a 1-based index."""
    number = vehicle_id[len(team):]
    return (bool(team) and vehicle_id.startswith(team) and number.isascii() and number.isdigit()
            and not number.startswith("0"))


def _first(tests: Iterable[tuple[bool, str]]) -> str | None:
    for ok, why in tests:
        if not ok:
            return why
    return None


def _vehicle(kind: str, key: str, expected_key: str, vehicle_id: str, team: str) -> list:
    return [(key == expected_key, f"{kind}.vehicle_id disagrees with the key"),
            (of_team(vehicle_id, team), f"{kind}.team is not the vehicle's")]


def _in_box(kind: str, name: str, p: Any, box: Box) -> tuple[bool, str]:
    return box.holds(p), f"{kind}.{name} outside the mission box"


def _state(key: str, s: VehicleState, box: Box) -> list:
    return [
        (key == keys.state_key(s.team, s.vehicle_id), "state.vehicle_id or team disagrees with "
         "the key"),
        (of_team(s.vehicle_id, s.team), "state.team is not the vehicle's"),
        (_time(s.t_s), "state.t_s out of range"),
        _in_box("state", "position_enu_m", s.position_enu_m, box),
        (box.bounds_speed(s.velocity_enu_m_s), "state.velocity_enu_m_s too fast"),
        (_real(s.lat_deg) and -90.0 <= s.lat_deg <= 90.0, "state.lat_deg outside [-90, 90]"),
        (_real(s.lon_deg) and -180.0 <= s.lon_deg <= 180.0, "state.lon_deg outside [-180, 180]"),
        (_real(s.alt_m) and abs(s.alt_m) <= MAX_ALT_M, "state.alt_m out of range"),
        (s.fix_type in FIX_TYPES, "state.fix_type not a GPS_FIX_TYPE"),
        (0 <= s.satellites <= 255, "state.satellites out of range"),
        (_real(s.hdop) and 0.0 <= s.hdop <= MAX_HDOP, "state.hdop out of range"),
        (_qualities(s.neighbours), "state.neighbours quality outside [0, 1]"),
        (s.dropped >= 0, "state.dropped negative")]


def _qualities(table: Mapping[str, float]) -> bool:
    return all(_real(q) and 0.0 <= q <= 1.0 for q in table.values())


def _sim(key: str, msg: Any, box: Box) -> list | None:
    if isinstance(msg, Truth):
        return [*_vehicle("truth", key, keys.truth_key(msg.vehicle_id), msg.vehicle_id, msg.team),
                (_time(msg.t_s), "truth.t_s out of range"),
                _in_box("truth", "position_enu_m", msg.position_enu_m, box),
                (box.bounds_speed(msg.velocity_enu_m_s), "truth.velocity_enu_m_s too fast")]
    if isinstance(msg, Beacon):
        return [*_vehicle("beacon", key, keys.beacon_key(msg.vehicle_id), msg.vehicle_id,
                          msg.team),
                (_time(msg.t_s), "beacon.t_s out of range"),
                _in_box("beacon", "position_enu_m", msg.position_enu_m, box)]
    if isinstance(msg, GnssSpoof):
        lo, hi = POWER_DBM
        return [(key == keys.gnss_key(msg.vehicle_id), "gnss.vehicle_id disagrees with the key"),
                (_real(msg.power_dbm) and lo <= msg.power_dbm <= hi,
                 f"gnss.power_dbm outside [{lo:g}, {hi:g}]"),
                _in_box("gnss", "position_enu_m", msg.position_enu_m, box),
                (_opt_time(msg.until_t_s), "gnss.until_t_s out of range"),
                (_time(msg.t_s), "gnss.t_s out of range")]
    if isinstance(msg, Jam):
        channel, name = keys.parse_sim_key(key) or ("", "")
        return [(channel == keys.JAM and name != "", "jam key names no jammer"),
                (len(msg.links) + len(msg.nodes) <= MAX_JAM_ENTRIES, "jam.links/nodes too many"),
                (_opt_time(msg.until_t_s), "jam.until_t_s out of range"),
                (_time(msg.t_s), "jam.t_s out of range")]
    if isinstance(msg, AdversaryReport):
        return [(key == keys.adversary_key(msg.source), "adversary.source disagrees with the key"),
                (_time(msg.t_s), "adversary.t_s out of range"),
                (_opt_time(msg.since_t_s) and _opt_time(msg.until_t_s),
                 "adversary.since_t_s/until_t_s out of range"),
                (all(box.holds(p) for p in msg.claimed_enu_m.values()),
                 "adversary.claimed_enu_m outside the mission box")]
    return None


def _picture(key: str, msg: Any, box: Box) -> list | None:
    if not isinstance(msg, PictureTrack | PlanRecord | Alert):
        return None
    kind = msg.KIND
    tests = [(speaks_for(key, msg), f"{kind}.team or vehicle_id disagrees with the key"),
             (_time(msg.t_s), f"{kind}.t_s out of range")]
    if isinstance(msg, PictureTrack):
        tests += [_in_box(kind, "position_enu_m", msg.position_enu_m, box),
                  (_real(msg.age_s) and 0.0 <= msg.age_s <= MAX_T_S, "track.age_s out of range"),
                  (_qualities(msg.neighbours), "track.neighbours quality outside [0, 1]")]
    elif isinstance(msg, PlanRecord):
        tests += [(msg.k >= 0, "plan.k negative"),
                  (all(box.holds(p) for p in msg.setpoints.values()),
                   "plan.setpoints outside the mission box"),
                  (all(_real(x) and x >= 0.0 for x in (msg.solve_ms, msg.solver_ms,
                                                      msg.latency_ms)),
                   "plan.solve_ms/solver_ms/latency_ms negative")]
    else:
        tests += [(msg.k >= 0, "alert.k negative")]
    return tests


def check(key: str, msg: Any, box: Box = WORLD) -> str | None:
    """Why a payload ``msg`` decoded from ``key`` is not believed, or None when it is.

    The body must agree with its key (the vehicle, team, source or jammer the key names; a
    vehicle id is its team's name and a 1-based index) and its values must be plausible:
    positions finite inside ``box``, speeds within ``box.max_speed_m_s``, link qualities in
    [0, 1], GNSS power within :data:`POWER_DBM`, mission times within +-:data:`MAX_T_S`.

    Parameters
    ----------
    key : str
        The key the sample arrived on.
    msg : payload
        The decoded payload (:mod:`~groundstation.protocol.sim`,
        :mod:`~groundstation.protocol.swarm` or :mod:`~groundstation.protocol.picture`).
    box : Box
        The believable positions and speeds (default :data:`WORLD`; a receiver with a
        mission passes :meth:`Box.around` its field).

    Returns
    -------
    str or None
        One short line naming the first field that fails (never its value), or None.
    """
    if isinstance(msg, VehicleState):
        return _first(_state(key, msg, box))
    if isinstance(msg, EstimatorReport):
        return _first([
            (key == keys.estimator_key(msg.team, msg.vehicle_id),
             "estimator.vehicle_id or team disagrees with the key"),
            (of_team(msg.vehicle_id, msg.team), "estimator.team is not the vehicle's"),
            (_time(msg.t_s), "estimator.t_s out of range"),
            (all(_real(x) and 0.0 <= x <= MAX_RATIO for x in (
                msg.pos_horiz_ratio, msg.pos_vert_ratio, msg.pos_horiz_accuracy_m)),
             "estimator ratio or accuracy outside [0, 1e6]")])
    if isinstance(msg, Setpoint):
        parsed = keys.parse_vehicle_key(key)
        return _first([(parsed is not None and parsed[2] == keys.SETPOINT,
                        "setpoint on a key that is no setpoint key"),
                       (_time(msg.t_s), "setpoint.t_s out of range"),
                       _in_box("setpoint", "position_enu_m", msg.position_enu_m, box)])
    if isinstance(msg, Command):
        parsed = keys.parse_vehicle_key(key)
        return _first([(parsed is not None and parsed[2] == keys.CMD,
                        "cmd on a key that is no cmd key"),
                       (_time(msg.t_s), "cmd.t_s out of range")])
    tests = _sim(key, msg, box)
    if tests is None:
        tests = _picture(key, msg, box)
    if tests is None:
        return f"unexpected payload {type(msg).__name__}"
    return _first(tests)


class Motion:
    """The position each key last claimed and was believed for, to refuse a claim that moves
    faster than physics (a lie interleaved with the honest sender's stream on its key).

    ``max_speed_m_s`` the fastest believable speed (``Box.max_speed_m_s``). A claim may move
    ``max_speed_m_s`` x dt + ``slack_m`` from the last believed one, dt the sender's time step
    but at most ``lag_s`` more than the receiver's (a sender cannot buy room by stamping times
    ahead). A last believed claim older than ``forget_s`` (receiver's mission s) is forgotten:
    a vehicle restarted elsewhere is refused for that long, then followed. Keeps at most
    ``max_keys`` keys.
    """

    def __init__(self, max_speed_m_s: float, *, slack_m: float = 1.0, lag_s: float = 1.0,
                 forget_s: float = 2.0, max_keys: int = 10_000) -> None:
        self.max_speed_m_s, self.slack_m, self.lag_s = max_speed_m_s, slack_m, lag_s
        self.forget_s, self.max_keys = forget_s, max_keys
        self._last: dict[str, tuple[float, float, tuple[float, ...]]] = {}

    def rebase(self, jump_s: float) -> None:
        """The receiver's mission clock jumped by ``jump_s``: shift the receipt times kept."""
        self._last = {k: (s, r + jump_s, p) for k, (s, r, p) in self._last.items()}

    def moved(self, key: str, sent_t_s: float, received_t_s: float,
              position_enu_m: Iterable[float]) -> bool:
        """Whether the claim of ``position_enu_m`` on ``key`` (sent at ``sent_t_s``, received
        at ``received_t_s``, mission s) moved faster than physics since the last believed one
        (False: it is now the last believed one)."""
        p = tuple(float(c) for c in position_enu_m)
        last = self._last.get(key)
        if last is not None and received_t_s - last[1] <= self.forget_s:
            dt = max(0.0, min(sent_t_s - last[0], received_t_s - last[1] + self.lag_s))
            if math.dist(p, last[2]) > self.max_speed_m_s * dt + self.slack_m:
                return True
        elif last is None and len(self._last) >= self.max_keys:
            self._last.clear()
        self._last[key] = (sent_t_s, received_t_s, p)
        return False


def screened(kind: type | tuple[type, ...], key: str, data: bytes | bytearray | memoryview,
             box: Box = WORLD) -> tuple[Any, str | None, str]:
    """Decode ``data`` (one payload class ``kind``, or any of a tuple of them) from ``key`` and
    :func:`check` it: what a reader needs in one call.

    Returns
    -------
    (payload, None, "")
        When it decodes and is believed.
    (None, reason, detail)
        Otherwise: ``reason`` a short line for a counter (``"<kind> malformed"`` when it does
        not decode), ``detail`` the codec's message (or the reason again), for a log line.
    """
    kinds = kind if isinstance(kind, tuple) else (kind,)
    try:
        msg = decode(kinds[0], data) if len(kinds) == 1 else decode_any(data, kinds)
    except PayloadError as exc:
        return None, f"{'/'.join(k.KIND for k in kinds)} malformed", str(exc)
    why = check(key, msg, box)
    return (msg, None, "") if why is None else (None, why, why)


class Refusals(Counter):
    """Payloads a receiver refused, counted by reason (a ``Counter[str]``), each kind logged.

    ``where`` names the receiver in its log lines. The first refusal of each (key, reason) is
    logged at WARNING with its detail; after that, a summary line per reason when its count
    reaches 10, 100, 1000, ... (a flood costs a few lines). Thread-safe: :meth:`refuse` may be
    called from Zenoh threads. Read it as a Counter (``refusals[reason]``, ``refusals.total()``).
    """

    #: Distinct (key, reason) pairs remembered for their first log line; beyond, per reason only.
    MAX_SEEN = 4096

    def __init__(self, where: str, logger: logging.Logger | None = None) -> None:
        super().__init__()
        self.where = where
        self._log = logger or log
        self._seen: set[tuple[str, str]] = set()
        self._lock = threading.Lock()

    def refuse(self, key: str, reason: str, detail: str = "") -> None:
        """Count one refusal of a sample on ``key`` for ``reason``; log it if its kind is new."""
        with self._lock:
            self[reason] += 1
            n = self[reason]
            pair = (key if len(self._seen) < self.MAX_SEEN else "", reason)
            first = pair not in self._seen
            if first:
                self._seen.add(pair)
        if first:
            extra = f" ({detail[:160]})" if detail and detail != reason else ""
            self._log.warning("%s: refused a payload on %s: %s%s", self.where, key[:120],
                              reason, extra)
        elif n >= 10 and str(n).rstrip("0") == "1":
            self._log.warning("%s: refused %d payloads so far: %s (latest on %s)", self.where, n,
                              reason, key[:120])

    def copy(self) -> Counter[str]:
        """A plain ``Counter`` of the counts so far."""
        with self._lock:
            return Counter(self)

    def lines(self) -> list[str]:
        """One plain line per reason, most frequent first (for a process's problems)."""
        with self._lock:
            items = sorted(self.items(), key=lambda kv: (-kv[1], kv[0]))
        return [f"{self.where}: refused {n} payload(s): {reason}" for reason, n in items]
