"""A UGV team's C2 link over Zenoh (``swarm/<team>/**``), implementing :class:`TeamLink`."""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from groundstation.protocol import keys
from groundstation.protocol.checks import WORLD, Box, Refusals, screened
from groundstation.protocol.payload import encode
from groundstation.protocol.swarm import Command, EstimatorReport, Setpoint, VehicleState
from groundstation.protocol.vocab import CommandKind, Vec3
from groundstation.transport.c2 import C2Error, C2Spec, register_link
from groundstation.transport.team_link import Track
from groundstation.transport.zenoh_link import subscribe

#: Seconds (on the link's clock) after :meth:`ZenohTeamLink.start` before a vehicle
#: whose liveliness token was never seen is reported.
LIVELINESS_GRACE_S = 3.0


class ZenohTeamLink:
    """Command and control of one Zenoh team on an already opened session.

    Subscribes ``swarm/<team>/*/state`` (telemetry, :class:`VehicleState`) and the
    liveliness tokens ``swarm/<team>/*``; publishes ``swarm/<team>/<id>/setpoint``
    (:class:`Setpoint`) and ``.../cmd`` (:class:`Command`) on publishers declared
    once per vehicle. The session is the caller's: :meth:`close` leaves it open.

    Order of use, as with PX4: the vehicle refuses offboard unless it has fresh
    setpoints, so stream :meth:`send_setpoint` first, then :meth:`engage` (which
    re-sends the latest setpoint just before its ``offboard`` command), and keep
    streaming faster than the vehicle's setpoint timeout (default 1 s mission time).

    Parameters
    ----------
    session : zenoh.Session
        Open session (peer mode; see :func:`groundstation.transport.zenoh_link.open_session`).
    team : str
        Team name, the second key segment (``"ugv"``).
    vehicles : tuple of str
        The team's vehicle ids; telemetry of other ids is ignored (and counted).
    clock : callable
        Monotonic seconds; stamps :attr:`Track.received_s` and times the liveliness grace.
    mission_now_s : callable or None
        Mission seconds stamped as ``t_s`` on setpoints and commands (receivers judge
        freshness on their own receipt time, never on it); None: seconds since
        :meth:`start` on ``clock``.
    box : Box
        Where a state may put a vehicle (``Mission.box()``; default
        :data:`~groundstation.protocol.checks.WORLD`).

    A state that is malformed, speaks for another vehicle or team than its key, or says
    what no vehicle can (:func:`~groundstation.protocol.checks.check`) is dropped: counted
    per vehicle in :meth:`problems` and by reason in ``refusals`` (a
    :class:`~groundstation.protocol.checks.Refusals`, a Counter), logged once per kind.
    """

    def __init__(self, session: zenoh.Session, team: str, vehicles: Sequence[str],
                 clock: Callable[[], float] = time.monotonic, *,
                 mission_now_s: Callable[[], float] | None = None,
                 liveliness_grace_s: float = LIVELINESS_GRACE_S, box: Box = WORLD) -> None:
        if not team or "/" in team or any(c in team for c in "*$#?"):
            raise ValueError(f"team {team!r} is not a single key segment")
        self.session = session
        self.team = team
        self.vehicles = tuple(vehicles)
        self._clock = clock
        self._mission_now_s = mission_now_s
        self._grace_s = float(liveliness_grace_s)
        self.box = box
        self.refusals = Refusals(f"{team} team link")
        self._lock = threading.Lock()
        self._tracks: dict[str, Track] = {}
        self._estimator: dict[str, dict[str, float]] = {}  # what each one's estimator said last
        self._last_setpoint: dict[str, Vec3] = {}
        self._alive: set[str] = set()
        self._ever_alive: set[str] = set()
        self._lost: Counter[str] = Counter()
        self._dropped: Counter[str] = Counter()  # vehicle id (or key) -> malformed states
        self._last_error: dict[str, str] = {}
        self._ignored: Counter[str] = Counter()  # key -> states of vehicles not in the team
        self._send_errors: Counter[str] = Counter()
        self._setpoint_pubs: dict[str, zenoh.Publisher] = {}
        self._cmd_pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list = []
        self._started_s: float | None = None
        self._closed = False

    @classmethod
    def from_spec(cls, spec: C2Spec, session: zenoh.Session | None) -> ZenohTeamLink:
        """The link of ``spec`` on the process's ``session`` (team, vehicles, both clocks)."""
        if session is None:
            raise C2Error(f"--c2 zenoh: team {spec.team} needs an open Zenoh session")
        return cls(session, spec.team, spec.vehicle_ids, spec.clock,
                   mission_now_s=spec.mission_now_s, box=spec.box or WORLD)

    # --- lifecycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Declare the publishers and subscribers (idempotent)."""
        with self._lock:
            if self._started_s is not None or self._closed:
                return
            self._started_s = self._clock()
        for vid in self.vehicles:
            self._setpoint_pubs[vid] = self.session.declare_publisher(
                keys.setpoint_key(self.team, vid), priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True)
            self._cmd_pubs[vid] = self.session.declare_publisher(
                keys.cmd_key(self.team, vid), priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True)
        self._subs.append(subscribe(self.session, keys.team_channel(self.team, keys.STATE),
                                    self._on_state, on_error=self._on_callback_error))
        self._subs.append(subscribe(self.session, keys.team_channel(self.team, keys.ESTIMATOR),
                                    self._on_estimator, on_error=self._on_callback_error))
        self._subs.append(self.session.liveliness().declare_subscriber(
            keys.team_vehicles(self.team), self._on_liveliness, history=True))

    def close(self) -> None:
        """Undeclare publishers and subscribers (the session stays open); safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for entity in [*self._subs, *self._setpoint_pubs.values(), *self._cmd_pubs.values()]:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass  # the session was closed first: nothing left to undeclare
        self._subs.clear()
        self._setpoint_pubs.clear()
        self._cmd_pubs.clear()

    def __enter__(self) -> ZenohTeamLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- receiving ----------------------------------------------------------------------

    def _believed(self, kind: type, key: str, payload: bytes) -> tuple[str, Any] | None:
        """``(vehicle, payload)`` of a sample of one of the team's vehicles that decodes and
        is believed; else None, the sample counted (ignored, or refused and dropped)."""
        parsed = keys.parse_vehicle_key(key)
        vid = parsed[1] if parsed else key
        if vid not in self.vehicles:
            with self._lock:
                self._ignored[key] += 1
            return None
        msg, why, detail = screened(kind, key, payload, self.box)
        if why is not None:
            self.refusals.refuse(key, why, detail)
            with self._lock:
                self._dropped[vid] += 1
                self._last_error[vid] = detail
            return None
        return vid, msg

    def _on_estimator(self, key: str, payload: bytes) -> None:
        got = self._believed(EstimatorReport, key, payload)
        if got is not None:
            vid, e = got
            with self._lock:
                self._estimator[vid] = {"gps_glitch": float(e.gps_glitch),
                                        "pos_horiz_ratio": e.pos_horiz_ratio}

    def _on_state(self, key: str, payload: bytes) -> None:
        received_s = self._clock()
        got = self._believed(VehicleState, key, payload)
        if got is None:
            return
        vid, s = got
        extra = {"t_s": s.t_s, "lat_deg": s.lat_deg, "lon_deg": s.lon_deg, "alt_m": s.alt_m,
                 "fix_type": float(s.fix_type), "satellites": float(s.satellites),
                 "hdop": s.hdop, "dropped": float(s.dropped)}
        with self._lock:
            extra |= self._estimator.get(vid, {})  # as a UAV's ESTIMATOR_STATUS rides its track
        track = Track(vid, s.position_enu_m, s.velocity_enu_m_s, dict(s.neighbours), s.mode,
                      s.armed, received_s, extra)
        with self._lock:
            self._tracks[vid] = track

    def _on_callback_error(self, key: str, exc: BaseException) -> None:
        with self._lock:
            self._dropped[key] += 1
            self._last_error[key] = f"{type(exc).__name__}: {exc}"

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        _, vid = keys.parse_token_key(str(sample.key_expr)) or ("", "")
        if vid not in self.vehicles:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(vid)
                self._ever_alive.add(vid)
            else:
                self._alive.discard(vid)
                self._lost[vid] += 1

    def tracks(self) -> dict[str, Track]:
        """Latest track per vehicle heard so far (of any age; judge it on ``received_s``)."""
        with self._lock:
            return dict(self._tracks)

    def alive(self) -> set[str]:
        """Vehicles whose liveliness token is present now."""
        with self._lock:
            return set(self._alive)

    # --- sending ------------------------------------------------------------------------

    def _t_s(self) -> float:
        if self._mission_now_s is not None:
            return float(self._mission_now_s())
        return self._clock() - (self._started_s or 0.0)

    def _check(self, vehicle_id: str) -> None:
        if vehicle_id not in self.vehicles:
            raise ValueError(f"{vehicle_id!r} is not a vehicle of team {self.team!r}")

    def _put(self, pubs: dict[str, zenoh.Publisher], vehicle_id: str, payload: bytes) -> None:
        pub = pubs.get(vehicle_id)
        if pub is None:  # not started, or closed
            with self._lock:
                self._send_errors[f"{vehicle_id}: link not started or closed"] += 1
            return
        try:
            pub.put(payload)
        except zenoh.ZError as exc:
            with self._lock:
                self._send_errors[f"{vehicle_id}: cannot publish: {exc}"] += 1

    def send_setpoint(self, vehicle_id: str, position_enu_m: Vec3) -> None:
        """Publish one position setpoint (ENU metres).

        Raises ValueError (``PayloadError``) for a vehicle not in the team or a
        non-finite position; network trouble is only counted (see :meth:`problems`).
        """
        self._check(vehicle_id)
        x, y, z = (float(c) for c in position_enu_m)
        payload = encode(Setpoint((x, y, z), self._t_s()))
        with self._lock:
            self._last_setpoint[vehicle_id] = (x, y, z)
        self._put(self._setpoint_pubs, vehicle_id, payload)

    def command(self, vehicle_id: str, command: str) -> None:
        """Publish one command: ``arm``, ``disarm``, ``hold`` or ``offboard``."""
        self._check(vehicle_id)
        self._put(self._cmd_pubs, vehicle_id, encode(Command(command, self._t_s())))

    def engage(self, vehicle_id: str) -> None:
        """Arm and enter offboard (idempotent; resend freely until the track shows
        ``armed`` and mode ``offboard``). Send a setpoint first: without a fresh one the
        vehicle refuses offboard; the latest one sent is repeated just before ``offboard``."""
        self.command(vehicle_id, CommandKind.ARM)
        with self._lock:
            last = self._last_setpoint.get(vehicle_id)
        if last is not None:
            self.send_setpoint(vehicle_id, last)
        self.command(vehicle_id, CommandKind.OFFBOARD)

    # --- health -------------------------------------------------------------------------

    def problems(self) -> list[str]:
        """Plain-language problems seen so far: liveliness tokens gone (or never seen
        after the grace time), telemetry dropped (malformed or refused by
        :func:`~groundstation.protocol.checks.check`: the latest reason), telemetry of
        strangers, failed publications."""
        now = self._clock()
        with self._lock:
            out = []
            for vid in self.vehicles:
                if self._lost[vid] and vid not in self._alive:
                    out.append(f"{vid}: liveliness token gone (simulator or vehicle down)")
                elif self._lost[vid]:
                    out.append(f"{vid}: liveliness token was lost {self._lost[vid]} time(s), "
                               "back now")
                elif (vid not in self._ever_alive and self._started_s is not None
                      and now - self._started_s >= self._grace_s):
                    out.append(f"{vid}: no liveliness token on swarm/{self.team}/{vid} "
                               "(simulator not running, or not connected?)")
            for who, n in sorted(self._dropped.items()):
                out.append(f"{who}: dropped {n} malformed state payload(s); last: "
                           f"{self._last_error.get(who, '?')}")
            for key, n in sorted(self._ignored.items()):
                out.append(f"{key}: ignored {n} state(s) of a vehicle not in team "
                           f"{self.team!r} {list(self.vehicles)}")
            for what, n in sorted(self._send_errors.items()):
                out.append(f"{what} ({n} time(s))")
            return out


register_link("zenoh", ZenohTeamLink.from_spec)
