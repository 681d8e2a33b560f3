"""The physics bus ``sim/**`` on Zenoh: truth, radio beacons, jamming and counterfeit GNSS.

Key space (keys in :mod:`groundstation.protocol.keys`, payloads in :mod:`groundstation.protocol.sim`):

- ``sim/truth/<id>``  :class:`Truth`, published by the vehicle's simulator;
- ``sim/beacon/<id>`` :class:`Beacon` (TRUE position), published at ``beacon_rate_hz``;
- ``sim/jam/<jammer>`` :class:`Jam`, read by every simulator into its :class:`JamState`;
- ``sim/gnss/<id>``   :class:`GnssSpoof`, read by the simulator hosting ``<id>``.

Each simulator process hosting vehicles owns one :class:`PhysicsBus`. Zenoh
callbacks only enqueue bytes; all decoding and model updates happen in
:meth:`PhysicsBus.poll` on the simulator's own thread, so the vehicles need no
locks. Beacons between vehicles of the same process are delivered directly
(no network hop); remote ones arrive over Zenoh.
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Mapping

import numpy as np
import zenoh

from groundstation.model.links import LinkModel, weight
from groundstation.protocol import keys
from groundstation.protocol.checks import WORLD, Box, Motion, Refusals, check
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import PayloadError, decode, encode
from groundstation.protocol.sim import Beacon, GnssSpoof, Jam, Truth
from groundstation.transport.zenoh_link import subscribe
from sim_vehicles.gnss import GnssSignal
from sim_vehicles.radio import JamState, NeighbourTable, measured_quality
from sim_vehicles.vehicle import SimVehicle, vec3


class Refused(PayloadError):
    """A well-formed sample the bus does not believe; ``reason`` says why (its counter key)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


#: Upper bound of queued, unprocessed bus samples; beyond it samples are dropped (counted).
INBOX_MAX = 20000


class PhysicsBus:
    """One simulator's side of the physics bus. Stable API, used by the UGV and UAV sims.

    Parameters
    ----------
    session : zenoh.Session
        An open session (see :func:`groundstation.transport.zenoh_link.open_session`).
    vehicles : dict of str to SimVehicle
        The vehicles this process hosts, by id. The bus reads their TRUE
        ``position_enu_m``/``velocity_enu_m_s``; it never moves them.
    links : LinkModel
        The mission's link laws (the radio model).
    clock : MissionClock
        Mission clock (used only where a method's ``t_s`` is omitted).
    beacon_rate_hz, truth_rate_hz : float
        Mission-time rates of the beacon and truth streams.
    neighbour_window_s : float
        A neighbour is listed while its latest beacon is at most this old.
    quality_noise : float
        1-sigma absolute noise of each heard quality (:func:`measured_quality`;
        the mission's ``radio.quality_noise``); 0: the model's exact quality.
    rng : numpy.random.Generator, optional
        Seeded source of that noise (default: seed 0).
    box : Box, optional
        Where a beacon or GNSS signal may put a vehicle and how fast a beacon may move
        (``Mission.box()``; default: the hosted vehicles' positions grown by
        :data:`~groundstation.protocol.checks.MARGIN_M`, the speed of
        :data:`~groundstation.protocol.checks.WORLD`).

    A bus hosting no vehicles (an adversary process) subscribes to nothing and
    publishes nothing.

    Use, once per simulator tick at mission time ``t_s`` (after ticking the vehicles):
    ``bus.publish(t_s)`` (processes received samples, then publishes truth and
    beacons when due); read ``bus.neighbours(id, t_s)`` for telemetry and pass
    ``bus.counterfeit_for(id, t_s)`` to ``SimVehicle.tick``. Counters:
    ``bus.dropped`` (malformed or overflowing samples, total) and
    ``bus.dropped_by_kind`` (a Counter by channel); of those, ``bus.refusals`` (a
    :class:`~groundstation.protocol.checks.Refusals`, a Counter by reason) counts each
    sample refused and why: malformed, a body that disagrees with its key
    (:func:`~groundstation.protocol.checks.check`), an implausible value, a beacon that
    speaks for a vehicle this process hosts or whose claimed position moved faster than
    ``box.max_speed_m_s`` allows since the previous one
    (:class:`~groundstation.protocol.checks.Motion`). ``bus.jam`` is the JamState in force.
    Call ``bus.close()`` before closing the session.
    """

    def __init__(self, session: zenoh.Session, vehicles: Mapping[str, SimVehicle],
                 links: LinkModel, clock: MissionClock, *, beacon_rate_hz: float = 5.0,
                 truth_rate_hz: float = 10.0, neighbour_window_s: float = 1.0,
                 quality_noise: float = 0.0, rng: np.random.Generator | None = None,
                 box: Box | None = None) -> None:
        if not (beacon_rate_hz > 0 and truth_rate_hz > 0):
            raise ValueError("beacon_rate_hz and truth_rate_hz must be > 0")
        if not quality_noise >= 0:
            raise ValueError(f"quality_noise must be >= 0, got {quality_noise}")
        self.quality_noise = float(quality_noise)
        self.rng = np.random.default_rng(0) if rng is None else rng
        self.session = session
        self.vehicles = dict(vehicles)
        self.links = links
        self.clock = clock
        self.beacon_period_s = 1.0 / beacon_rate_hz
        self.truth_period_s = 1.0 / truth_rate_hz
        self.jam = JamState()
        self.neighbour_window_s = float(neighbour_window_s)
        self.tables = {v: NeighbourTable(neighbour_window_s) for v in self.vehicles}
        self.dropped = 0
        self.dropped_by_kind: Counter[str] = Counter()
        self.received = 0
        self.refusals = Refusals("physics bus")
        self.box = box if box is not None else WORLD if not self.vehicles else Box.around(
            [v.position_enu_m for v in self.vehicles.values()], max_speed_m_s=WORLD.max_speed_m_s)
        self._motion = Motion(self.box.max_speed_m_s)  # each remote radio's last claim
        self._ids = list(self.vehicles)
        self._teams = np.array([self.vehicles[v].team for v in self._ids])
        self._spoof: dict[str, dict[str, tuple[GnssSignal, float | None]]] = {
            v: {} for v in self.vehicles}
        self._next_beacon_t = -np.inf
        self._next_truth_t = -np.inf
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._lock = threading.Lock()
        self._truth_pub = {v: session.declare_publisher(keys.truth_key(v)) for v in self._ids}
        self._beacon_pub = {v: session.declare_publisher(keys.beacon_key(v)) for v in self._ids}
        self._subs = [] if not self.vehicles else [
            subscribe(session, keys.sim_channel(keys.BEACON), self._enqueue, remote_only=True),
            subscribe(session, keys.sim_channel(keys.JAM), self._enqueue),
            subscribe(session, keys.sim_channel(keys.GNSS), self._enqueue),
        ]

    # Zenoh thread -----------------------------------------------------------------------

    def _enqueue(self, key: str, payload: bytes) -> None:
        channel, name = keys.parse_sim_key(key) or ("", "")
        if channel == keys.GNSS and name not in self.vehicles:
            return
        if len(self._inbox) >= INBOX_MAX:
            with self._lock:
                self.dropped += 1
                self.dropped_by_kind["overflow"] += 1
            return
        self._inbox.append((key, payload))

    # Simulator thread -------------------------------------------------------------------

    def poll(self, t_s: float) -> int:
        """Apply every queued sample at mission time ``t_s``; returns how many were valid."""
        n = 0
        rx_pos: list[np.ndarray] = []  # the hosted vehicles' positions, read once per poll
        while self._inbox:
            key, payload = self._inbox.popleft()
            kind = (keys.parse_sim_key(key) or ("?", ""))[0]
            try:
                self._apply(kind, key, payload, t_s, rx_pos)
                n += 1
            except PayloadError as exc:
                self.refusals.refuse(key, getattr(exc, "reason", f"{kind or '?'} malformed"),
                                     str(exc))
                with self._lock:
                    self.dropped += 1
                    self.dropped_by_kind[kind] += 1
        self.received += n
        return n

    def _apply(self, kind: str, key: str, payload: bytes, t_s: float,
               rx_pos: list[np.ndarray]) -> None:
        if kind == keys.BEACON:
            b = self._checked(key, decode(Beacon, payload))
            if b.vehicle_id in self.vehicles:
                raise Refused("beacon.vehicle_id hosted here")
            if self._motion.moved(key, b.t_s, t_s, b.position_enu_m):
                raise Refused("beacon.position_enu_m moved faster than a vehicle can")
            if not rx_pos:  # nothing moves during a poll: 500 beacons a second, one read
                rx_pos.append(self._positions())
            self._hear(b.vehicle_id, b.team, np.array(b.position_enu_m), t_s, rx_pos[0])
        elif kind == keys.JAM:
            j = self._checked(key, decode(Jam, payload))
            for a, b in j.links:
                self.jam.jam_link(a, b, j.until_t_s)
            for node in j.nodes:
                self.jam.flood(node, j.until_t_s)
        elif kind == keys.GNSS:
            g = self._checked(key, decode(GnssSpoof, payload))
            signal = GnssSignal(g.source, g.power_dbm, g.position_enu_m)
            self._spoof[g.vehicle_id][g.source] = (signal, g.until_t_s)
        else:
            raise Refused(f"unexpected channel {kind[:20]!r}")

    def _checked(self, key: str, msg):
        """``msg`` if :func:`~groundstation.protocol.checks.check` believes it, else Refused."""
        why = check(key, msg, self.box)
        if why is not None:
            raise Refused(why)
        return msg

    def _positions(self) -> np.ndarray:
        return np.array([self.vehicles[v].position_enu_m for v in self._ids], dtype=float)

    def _hear(self, tx_id: str, tx_team: str, tx_pos: np.ndarray, t_s: float,
              rx_pos: np.ndarray | None = None) -> None:
        """Every hosted receiver hears a beacon with the model quality at TRUE positions,
        plus measurement noise (a reading clipped to 0 is not heard this time)."""
        if rx_pos is None:
            rx_pos = self._positions()
        d = np.linalg.norm(rx_pos - tx_pos[None, :], axis=1)
        same = self._teams == tx_team
        q = np.where(same, weight(d, self.links.same_team), weight(d, self.links.cross_team))
        q = measured_quality(q, self.quality_noise, self.rng)
        jam_any = bool(self.jam.links or self.jam.nodes)
        for i in np.flatnonzero(q > 0.0):
            rx = self._ids[i]
            if rx == tx_id or (jam_any and not self.jam.heard(rx, tx_id, t_s)):
                continue
            self.tables[rx].observe(tx_id, float(q[i]), t_s)

    def publish(self, t_s: float) -> None:
        """Process received samples, then publish truth and beacons if due at ``t_s``."""
        self.poll(t_s)
        if t_s >= self._next_truth_t:
            self._next_truth_t = max(self._next_truth_t + self.truth_period_s, t_s)
            for v in self._ids:
                veh = self.vehicles[v]
                msg = Truth(v, veh.team, float(t_s), vec3(veh.position_enu_m),
                            vec3(veh.velocity_enu_m_s))
                self._truth_pub[v].put(encode(msg, validate=False))
        if t_s >= self._next_beacon_t:
            self._next_beacon_t = max(self._next_beacon_t + self.beacon_period_s, t_s)
            rx_pos = self._positions()
            for i, v in enumerate(self._ids):
                veh = self.vehicles[v]
                beacon = Beacon(v, veh.team, float(t_s), vec3(rx_pos[i]))
                self._beacon_pub[v].put(encode(beacon, validate=False))
                self._hear(v, veh.team, rx_pos[i], t_s, rx_pos)

    def neighbours(self, vehicle_id: str, t_s: float | None = None) -> dict[str, float]:
        """``{tx_id: quality}`` heard by ``vehicle_id`` within the window (a flooded
        vehicle hears nobody, also not what it heard before being flooded)."""
        t = self.clock.now_s() if t_s is None else t_s
        if self.jam.flooded(vehicle_id, t):
            return {}
        return {k: q for k, q in self.tables[vehicle_id].neighbours(t).items()
                if not self.jam.link_jammed(vehicle_id, k, t) and not self.jam.flooded(k, t)}

    def counterfeit_for(self, vehicle_id: str, t_s: float | None = None) -> list[GnssSignal]:
        """Counterfeit GNSS signals on ``vehicle_id``'s antenna at ``t_s`` (expired: removed)."""
        t = self.clock.now_s() if t_s is None else t_s
        signals = self._spoof[vehicle_id]
        for source in [s for s, (_, u) in signals.items() if u is not None and t >= u]:
            del signals[source]
        return [sig for sig, _ in signals.values()]

    def rebase(self, jump_s: float) -> None:
        """The mission clock jumped by ``jump_s`` (a drill's clock adopted): shift what the
        bus keeps in mission time (its schedule, the radios heard). Jamming and GNSS
        signals keep their times: their senders stamp them on the drill's clock."""
        self._next_truth_t += jump_s
        self._next_beacon_t += jump_s
        for table in self.tables.values():
            table.rebase(jump_s)
        self._motion.rebase(jump_s)

    def close(self) -> None:
        """Undeclare the bus's subscribers and publishers (the session stays open)."""
        for s in self._subs:
            s.undeclare()
        for p in (*self._truth_pub.values(), *self._beacon_pub.values()):
            p.undeclare()
        self._subs = []
