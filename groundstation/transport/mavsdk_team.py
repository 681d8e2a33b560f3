"""TeamLink over MAVLink with the mavsdk package (4.x native binding): one Mavsdk, one port per UAV."""

from __future__ import annotations

import asyncio
import atexit
import json
import threading
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from groundstation.protocol.vocab import Vec3
from groundstation.transport.c2 import C2Spec, register_link
from groundstation.transport.mavlink_link import listen_addresses
from groundstation.transport.mavlink_team import MAX_RATE_HZ, MISSION_RATES_HZ
from groundstation.transport.mavlink_telemetry import track_mode
from groundstation.transport.team_link import Track

DISCOVERY_TIMEOUT_S = 5.0  # wall seconds before a UAV that was never heard is a problem
ENGAGE_SETTLE_S = 2.0  # after a successful engage, wait this long for the HEARTBEAT to show it
CLOSE_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class NamedValueFloat:
    """A NAMED_VALUE_FLOAT as ``mavlink_direct`` delivers it, shaped for NeighbourAssembler."""

    name: str
    time_boot_ms: int
    value: float


def named_value_float(fields_json: str) -> NamedValueFloat | None:
    """Decode ``MavlinkMessage.fields_json`` of a NAMED_VALUE_FLOAT; None if malformed."""
    try:
        d = json.loads(fields_json)
        return NamedValueFloat(str(d["name"]), int(d["time_boot_ms"]), float(d["value"]))
    except (ValueError, KeyError, TypeError, OverflowError):
        return None


def failure(vehicle_id: str, operation: str, exc: BaseException) -> str:
    """The plain problem line for a failed MAVSDK call, with a hint for the usual causes."""
    result = getattr(exc, "result", None)
    why = result.name if result is not None else (str(exc) or type(exc).__name__)
    hint = ""
    if why in ("TIMEOUT", "CONNECTION_ERROR"):
        hint = (" (no answer: a vehicle that requires signing drops MAVSDK's unsigned "
                "commands; run the simulator with --no-signing)")
    elif why == "COMMAND_DENIED":
        hint = " (the vehicle refused it)"
    return f"{vehicle_id}: MAVSDK {operation} failed: {why}{hint}"


@dataclass(frozen=True)
class _Seen:
    """What MAVSDK last told us about one UAV (replaced whole, under the link's lock)."""

    position_enu_m: Vec3 | None = None
    velocity_enu_m_s: Vec3 = (0.0, 0.0, 0.0)
    px4_mode: str | None = None
    armed: bool = False
    landed_state: int = 0
    neighbours: tuple[tuple[str, float], ...] = ()
    received_s: float | None = None

    @property
    def mode(self) -> str:
        return track_mode(self.px4_mode, self.armed, self.landed_state)


class _Uav:
    """MAVSDK plugins and loop-side bookkeeping of one discovered UAV (loop thread only)."""

    def __init__(self, system: Any, system_id: int) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.system, self.system_id = system, system_id
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.direct = MavlinkDirectAsync(system)
        self.setpoint_wanted = asyncio.Event()
        self.setpoint_sent = False
        self.engaging = False
        self.engaged_s = -1e9


class MavsdkTeamLink:
    """The UAV team's C2 through MAVSDK 4 (``mavsdk`` native binding), unsigned.

    One ``Mavsdk`` instance with one ``udpin://HOST:BASE + k - 1`` connection per UAV
    (``spec.address`` is ``udpin://HOST:BASE``, the simulator's ``--gcs udpout://HOST:BASE``);
    times on ``spec.clock``, stream rates scaled by ``spec.speedup``;
    discovered systems are mapped by system id (k is the team's k-th vehicle). MAVSDK
    runs on an asyncio loop in a background thread; every TeamLink method only hands
    work to that loop and returns at once (:meth:`close` waits for the loop to end).

    - Position and velocity: ``telemetry.position_velocity_ned`` (NED -> mission ENU:
      x = east, y = north, z = -down); armed, flight mode and landed state from the
      telemetry plugin (``mode`` as :func:`~groundstation.transport.mavlink_telemetry.track_mode`).
    - Neighbour tables: NAMED_VALUE_FLOAT through the ``mavlink_direct`` plugin (its
      JSON fields), decoded by :class:`~groundstation.protocol.mavlink_codec.NeighbourAssembler`
      exactly as the pymavlink link does.
    - Stream rates: SET_MESSAGE_INTERVAL through ``mavlink_direct.send_command``, the same
      mission-time rates as :class:`~groundstation.transport.mavlink_team.MavlinkTeamLink`.
    - :meth:`engage`: one position setpoint, ``action.arm()``, ``offboard.start()``;
      :meth:`send_setpoint`: ``offboard.set_position_ned`` (MAVSDK resends it at 20 Hz).

    Not done with MAVSDK: signing (the binding has no signing API, so the UAVs must run
    ``--no-signing``; against a signing vehicle the commands time out and
    :meth:`problems` says so) and a .tlog (its udpin connections hand out decoded
    messages only; a ``raw://`` connection fed from our own sockets could give the bytes,
    and a re-signing shim, at the cost of routing N UAVs through one raw stream): use
    :class:`MavlinkTeamLink` for both. So ``spec.signing_key`` and ``spec.tap`` are unused.
    """

    def __init__(self, spec: C2Spec, *, discovery_timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
        self.team = spec.team
        self.vehicles = spec.vehicle_ids
        self.urls = {v: str(a) for v, a in zip(
            self.vehicles, listen_addresses(spec.address, len(self.vehicles)), strict=True)}
        self._vehicle_of = {k + 1: v for k, v in enumerate(self.vehicles)}
        self.speedup, self.clock = spec.speedup, spec.clock
        self.discovery_timeout_s = discovery_timeout_s
        self._neighbours = nb.NeighbourAssembler(spec.mission_vehicle_ids)
        self._lock = threading.Lock()
        self._seen = {v: _Seen() for v in self.vehicles}
        self._problems: dict[tuple[str, str], str] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        # loop thread only:
        self._sdk: Any = None
        self._uavs: dict[str, _Uav] = {}
        self._targets: dict[str, Vec3] = {}
        self._tasks: set[asyncio.Task] = set()

    # -- lifecycle (caller's thread) ------------------------------------------------------
    def start(self) -> None:
        if self._loop is not None or self._closed:
            return
        self._loop = asyncio.new_event_loop()
        # the asyncio plugins run every blocking MAVSDK call in the default executor: size it
        # so that slow calls (a command waiting for its ack) never starve the setpoints
        self._loop.set_default_executor(ThreadPoolExecutor(
            max_workers=4 * len(self.vehicles) + 4, thread_name_prefix="mavsdk-call"))
        self._thread = threading.Thread(target=self._loop.run_forever, name="mavsdk-loop",
                                        daemon=True)
        self._thread.start()
        self._loop.call_soon_threadsafe(self._spawn, self._main())
        atexit.register(self.close)  # before mavsdk's own exit hook destroys the instance

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        loop = self._loop
        if loop is None:
            return
        atexit.unregister(self.close)
        try:
            asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(CLOSE_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - closing must not raise
            self._problem("link", "close", f"{self.team}: MAVSDK did not shut down cleanly: {exc!r}")
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(CLOSE_TIMEOUT_S)
        if not loop.is_running():
            loop.close()

    # -- TeamLink (caller's thread) -------------------------------------------------------
    def tracks(self) -> dict[str, Track]:
        with self._lock:
            seen = dict(self._seen)
        return {v: Track(v, s.position_enu_m, s.velocity_enu_m_s, dict(s.neighbours), s.mode,
                         s.armed, s.received_s)
                for v, s in seen.items() if s.position_enu_m is not None and s.received_s is not None}

    def send_setpoint(self, vehicle_id: str, position_enu_m: Vec3) -> None:
        self._call(self._want_setpoint, vehicle_id, tuple(float(c) for c in position_enu_m))

    def engage(self, vehicle_id: str) -> None:
        self._call(self._engage_soon, vehicle_id)

    def problems(self) -> list[str]:
        with self._lock:
            return list(self._problems.values())

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or self._closed:
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the loop closed meanwhile
            pass

    def _problem(self, vehicle_id: str, what: str, text: str | None) -> None:
        """Set (or with None clear) the current problem ``what`` of a vehicle."""
        with self._lock:
            if text is None:
                self._problems.pop((vehicle_id, what), None)
            else:
                self._problems[(vehicle_id, what)] = text

    def _update(self, vehicle_id: str, **changes: Any) -> None:
        with self._lock:
            self._seen[vehicle_id] = replace(self._seen[vehicle_id], **changes)

    # -- the loop thread --------------------------------------------------------------------
    def _spawn(self, coro: Any) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _main(self) -> None:
        from mavsdk import ComponentType
        from mavsdk.asyncio import Configuration, Mavsdk

        self._sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        for v, url in self.urls.items():
            try:
                await self._sdk.add_any_connection(url)
            except Exception as exc:  # noqa: BLE001 - MavsdkConnectionError and friends
                self._problem(v, "listen", f"{v}: MAVSDK cannot listen on {url}: {exc}")
        started = self.clock()
        while len(self._uavs) < len(self.vehicles):
            for system in await self._sdk.get_systems():
                sysid = await system.get_system_id()
                v = self._vehicle_of.get(sysid)
                if v is None:
                    self._problem(f"system {sysid}", "stranger",
                                  f"MAVSDK hears system id {sysid}, which is no UAV of team "
                                  f"{self.team} (ids 1..{len(self.vehicles)})")
                elif v not in self._uavs and await system.has_autopilot():
                    self._attach(v, system, sysid)
            if self.clock() - started > self.discovery_timeout_s:
                for v in self.vehicles:
                    if v not in self._uavs:
                        sysid = self.vehicles.index(v) + 1
                        self._problem(v, "discovery",
                                      f"{v}: no MAVLink system {sysid} heard on {self.urls[v]} "
                                      f"after {self.discovery_timeout_s:g} s (is the simulator "
                                      "sending there, --gcs udpout://HOST:BASE?)")
            await asyncio.sleep(0.2)

    def _attach(self, v: str, system: Any, sysid: int) -> None:
        u = self._uavs[v] = _Uav(system, sysid)
        self._problem(v, "discovery", None)
        tel = u.telemetry
        self._spawn(self._watch(v, "telemetry.position_velocity_ned",
                                tel.subscribe_position_velocity_ned(), self._on_position))
        self._spawn(self._watch(v, "telemetry.armed", tel.subscribe_armed(),
                                lambda v, x: self._update(v, armed=bool(x))))
        self._spawn(self._watch(v, "telemetry.flight_mode", tel.subscribe_flight_mode(),
                                lambda v, x: self._update(v, px4_mode=x.name)))
        self._spawn(self._watch(v, "telemetry.landed_state", tel.subscribe_landed_state(),
                                lambda v, x: self._update(v, landed_state=int(x))))
        self._spawn(self._watch(v, "mavlink_direct NAMED_VALUE_FLOAT",
                                u.direct.subscribe_message("NAMED_VALUE_FLOAT"), self._on_named))
        self._spawn(self._push_setpoints(v, u))
        self._spawn(self._request_rates(v, u))
        if v in self._targets:
            u.setpoint_wanted.set()

    async def _watch(self, v: str, what: str, stream: AsyncIterator[Any],
                     on: Callable[[str, Any], None]) -> None:
        try:
            async for x in stream:
                on(v, x)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 - reported, the other streams go on
            self._problem(v, what, failure(v, f"{what} subscription", exc))

    def _on_position(self, v: str, pv: Any) -> None:
        p, w = pv.position, pv.velocity
        self._update(v, position_enu_m=(p.east_m, p.north_m, -p.down_m),
                     velocity_enu_m_s=(w.east_m_s, w.north_m_s, -w.down_m_s),
                     received_s=self.clock())

    def _on_named(self, v: str, message: Any) -> None:
        m = named_value_float(message.fields_json)
        if m is None:
            return
        table = self._neighbours.feed(int(message.system_id), m)
        if table is not None:
            self._update(v, neighbours=tuple(table.items()))

    async def _request_rates(self, v: str, u: _Uav) -> None:
        """Mission-time stream rates (SET_MESSAGE_INTERVAL), as the pymavlink link asks."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        for mid, hz in MISSION_RATES_HZ.items():
            fields = {"target_system": u.system_id, "target_component": 1,
                      "command": mc.C.MAV_CMD_SET_MESSAGE_INTERVAL, "confirmation": 0,
                      "param1": float(mid), "param2": 1e6 / min(hz * self.speedup, MAX_RATE_HZ),
                      "param3": 0.0, "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0}
            msg = MavlinkMessage("COMMAND_LONG", 0, 0, u.system_id, 1, json.dumps(fields))
            try:
                ack = await u.direct.send_command(msg)
                result = json.loads(ack.fields_json or "{}").get("result", 0)
                self._problem(v, f"rate {mid}", None if result == 0 else
                              f"{v}: stream rate of message {mid} refused with MAV_RESULT {result}")
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # noqa: BLE001
                self._problem(v, f"rate {mid}", failure(v, f"SET_MESSAGE_INTERVAL({mid})", exc))

    def _want_setpoint(self, v: str, p: Vec3) -> None:
        self._targets[v] = p
        u = self._uavs.get(v)
        if u is not None:
            u.setpoint_wanted.set()

    async def _push_setpoints(self, v: str, u: _Uav) -> None:
        """Send the latest target whenever one is wanted (older ones are skipped)."""
        while True:
            await u.setpoint_wanted.wait()
            u.setpoint_wanted.clear()
            await self._set_position(v, u, self._targets[v])

    async def _set_position(self, v: str, u: _Uav, p: Vec3) -> bool:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw

        try:
            await u.offboard.set_position_ned(PositionNedYaw(p[1], p[0], -p[2], 0.0))
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001
            self._problem(v, "setpoint", failure(v, "offboard.set_position_ned", exc))
            return False
        u.setpoint_sent = True
        self._problem(v, "setpoint", None)
        return True

    def _engage_soon(self, v: str) -> None:
        u = self._uavs.get(v)
        if u is None or u.engaging or self.clock() - u.engaged_s < ENGAGE_SETTLE_S:
            return
        u.engaging = True
        self._spawn(self._engage(v, u))

    async def _engage(self, v: str, u: _Uav) -> None:
        """Setpoint first (PX4 refuses offboard without one), then arm, then offboard."""
        try:
            if not u.setpoint_sent:
                with self._lock:
                    here = self._seen[v].position_enu_m
                target = self._targets.get(v, here)
                if target is None or not await self._set_position(v, u, target):
                    return
            with self._lock:
                seen = self._seen[v]
            for name, call, needed in (("action.arm", u.action.arm, not seen.armed),
                                       ("offboard.start", u.offboard.start, True)):
                if not needed:
                    continue
                try:
                    await call()
                except asyncio.CancelledError:
                    raise
                except Exception as exc:  # noqa: BLE001 - ActionError, OffboardError
                    self._problem(v, name, failure(v, name, exc))
                    return
                self._problem(v, name, None)
            u.engaged_s = self.clock()
        finally:
            u.engaging = False

    async def _shutdown(self) -> None:
        """Cancel every task (subscriptions unsubscribe), let running MAVSDK calls return,
        then destroy the Mavsdk instance (plugins and systems first, as it does)."""
        me = asyncio.current_task()
        tasks = [t for t in self._tasks if t is not me]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await asyncio.get_running_loop().shutdown_default_executor()
        if self._sdk is not None:
            self._sdk.destroy()
        self._uavs.clear()


register_link("mavsdk", lambda spec, session: MavsdkTeamLink(spec))
