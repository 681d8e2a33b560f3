"""TeamLink over MAVLink 2 with pymavlink (through our codec): one UDP socket per UAV, signed."""

from __future__ import annotations

import selectors
import threading
from pathlib import Path
from typing import Any

from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol.mavlink_codec import C
from groundstation.protocol.vocab import Mode, Vec3
from groundstation.transport.c2 import C2Spec, register_link
from groundstation.transport.mavlink_forward import ForwardPort, MavlinkForward
from groundstation.transport.mavlink_link import UdpLink, listen_addresses
from groundstation.transport.mavlink_telemetry import READ_IDS, TelemetryAssembler
from groundstation.transport.team_link import Track

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = C.MAV_COMP_ID_MISSIONPLANNER
ACK_TIMEOUT_S = 2.0
#: Mission-time rates (Hz) the planner asks for, scaled by the speedup and capped at the
#: simulator's 100 Hz: at speedup 10 the default 10 Hz wall position stream would be
#: one sample per mission second, and the 2 Hz neighbour table one per five.
MISSION_RATES_HZ = {C.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0, C.MAVLINK_MSG_ID_HEARTBEAT: 2.0,
                    C.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 2.0}
MAX_RATE_HZ = 50.0


def read_key(path: Path) -> bytes:
    """The team's 32-byte signing key from a file of 64 hex characters."""
    return mc.load_signing_key(path)


class _Vehicle:
    """Per-UAV I/O state: socket, codec (own signing stream), receive and command times.
    What the vehicle reported lives in the team's :class:`TelemetryAssembler`."""

    def __init__(self, vehicle_id: str, system_id: int, address: str, key: bytes | None,
                 unix_s: float) -> None:
        self.vehicle_id, self.system_id = vehicle_id, system_id
        self.link = UdpLink(address)
        # frames the planner never reads (GLOBAL_POSITION_INT, ATTITUDE, ...: a fifth of a
        # 100-UAV team's 10,000 a second) are skipped by their header, still recorded raw
        self.codec = mc.MavlinkCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key=key, link_id=system_id,
                                     timestamp=mc.signing_timestamp(unix_s), wanted=READ_IDS)
        self.send_lock = threading.Lock()  # two threads send: stamps must leave in order
        self.received_s: float | None = None
        self.engage_sent_s: float | None = None
        self.acked_s: float | None = None
        self.rate_requests = 0
        self.rate_sent_s = 0.0
        self.empty = 0  # empty datagrams (nothing to parse or record)
        self.peer_moves = 0  # times the vehicle's verified frames came from a new address
        self.unsigned_ignored = 0  # unsigned frames (HEARTBEATs) a signing team did not apply


class MavlinkTeamLink:
    """The UAV team's C2 over MAVLink 2 UDP, as a ground station does it.

    UAV k (system id k) sends its telemetry to ``spec.address`` port + k - 1
    (``udpin://HOST:BASE``, the planner listens; the simulator's ``--gcs udpout://HOST:BASE``).
    With ``spec.signing_key``, every frame we send is signed (stamps from ``spec.unix``)
    and frames that do not verify are refused and reported. Receive, ack, engage and
    heartbeat times are on ``spec.clock`` alone. Every raw datagram, both ways, goes to
    ``spec.tap`` (the planner writes it to ``<vehicle>.tlog`` as MAVProxy does).
    Every UAV datagram is also relayed to each ``spec.forward`` ground station, and frames
    from those signed with the team key back to their UAV (:mod:`.mavlink_forward`); the
    forwards' counters are printed by :meth:`close`.
    """

    def __init__(self, spec: C2Spec) -> None:
        self.spec = spec
        self.team = spec.team
        self.vehicles = spec.vehicle_ids
        addresses = listen_addresses(spec.address, len(self.vehicles))
        self.key = spec.signing_key
        self.clock = spec.clock
        self.speedup = spec.speedup
        self._telemetry = TelemetryAssembler(self.vehicles, spec.mission_vehicle_ids)
        self._v: dict[str, _Vehicle] = {}
        self._forward: MavlinkForward | None = None
        try:
            for v, addr in zip(self.vehicles, addresses, strict=True):
                self._v[v] = _Vehicle(v, self._telemetry.system_id(v), str(addr), self.key,
                                      spec.unix())
            if spec.forward:
                self._forward = MavlinkForward(spec.forward, [v.system_id for v in self._v.values()],
                                               self.key, self._deliver, spec.unix())
        except (OSError, ValueError):
            for opened in self._v.values():
                opened.link.close()
            raise
        self._by_system = {v.system_id: v for v in self._v.values()}
        self._closed = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tap_failures = 0
        self._refused_since: dict[tuple[str, int], float] = {}  # (vehicle, command) -> first seen
        self._boot = self.clock()

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for v in self._v.values():
            v.link.close()
        if self._forward is not None and not self._closed:
            self._forward.close()
            for line in self._forward.summary(self.team):
                print(line, flush=True)
        if not self._closed:
            for line in self.rx_summary():
                print(line, flush=True)
        self._closed = True

    def rx_summary(self) -> list[str]:
        """One line per UAV whose socket received anything it dropped (malformed, unknown,
        refused or empty datagrams): what it accepted and what it dropped, by reason."""
        lines = []
        for v in self._v.values():
            c = v.codec.counters
            if c.malformed or c.unknown or c.rejected or v.empty:
                lines.append(
                    f"{self.team} planner: {v.vehicle_id} rx accepted={c.accepted} "
                    f"malformed={c.malformed} unknown={c.unknown} rejected_unsigned="
                    f"{c.rejected_unsigned} rejected_bad_signature={c.rejected_bad_signature} "
                    f"rejected_replayed={c.rejected_replayed} rejected_stale_stream="
                    f"{c.rejected_stale_stream} empty={v.empty} peer_moves={v.peer_moves}")
        return lines

    def security_counts(self) -> dict[str, object]:
        """What the link refused, for the planner's security file.

        Returns
        -------
        dict
            ``{"signing": bool, "vehicles": {vehicle: {counter: N}}, "forwards": [...]}``:
            per UAV socket ``accepted``, ``unsigned`` (frames refused unsigned),
            ``unsigned_ignored`` (unsigned HEARTBEATs let through by the codec, applied to
            nothing), ``bad_signature``, ``replayed``, ``stale_stream``, ``malformed``,
            ``unknown``, ``empty``, ``peer_moves``; per ``--mavlink-out`` its URL and
            :class:`~groundstation.transport.mavlink_forward.ForwardCounters`.
        """
        vehicles = {}
        for v in self._v.values():
            c = v.codec.counters
            vehicles[v.vehicle_id] = {
                "accepted": c.accepted, "unsigned": c.rejected_unsigned,
                "unsigned_ignored": v.unsigned_ignored, "bad_signature": c.rejected_bad_signature,
                "replayed": c.rejected_replayed, "stale_stream": c.rejected_stale_stream,
                "malformed": c.malformed, "unknown": c.unknown, "empty": v.empty,
                "peer_moves": v.peer_moves}
        forwards = self._forward.counts() if self._forward is not None else []
        return {"signing": self.key is not None, "vehicles": vehicles, "forwards": forwards}

    # -- receiving --------------------------------------------------------------------
    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for v in self._v.values():
            sel.register(v.link, selectors.EVENT_READ, v)
        forward = self._forward
        for port in forward.ports if forward is not None else ():
            sel.register(port, selectors.EVENT_READ, port)
        last_hb = 0.0
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.1):
                    v = key.data
                    if isinstance(v, ForwardPort):
                        forward.receive(v)
                        continue
                    for datagram, sender in v.link.receive_from():
                        if not datagram:
                            v.empty += 1
                            continue
                        self._log(v, "rx", datagram)
                        own = False
                        for r in v.codec.parse(datagram):
                            # the vehicle's system id, and signed when the team signs
                            own = own or (r.system_id == v.system_id
                                          and (self.key is None or r.signed))
                            self._on_message(v, r)
                        if own and v.link.peer != sender:
                            # reply where the vehicle's own (verified) frames come from, not
                            # to whoever sent the last datagram: a flood of junk at this port
                            # would take every setpoint and command away from the vehicle
                            v.link.reply_to(sender)
                            v.peer_moves += 1
                        if forward is not None:  # after our own parse: telemetry comes first
                            forward.relay_out(datagram)
                if self.clock() - last_hb >= 1.0:  # a GCS heartbeat, as MAVSDK and QGC send
                    last_hb = self.clock()
                    for v in self._v.values():
                        self._send(v, mc.gcs_heartbeat())
                        self._request_rates(v)
        finally:
            sel.close()

    def _on_message(self, v: _Vehicle, r: mc.Received) -> None:
        if r.system_id != v.system_id:  # another system on this UAV's socket: not ours
            return
        if self.key is not None and not r.signed:
            # signing on: an unsigned frame (a HEARTBEAT the codec lets through, as PX4 does)
            # never touches liveness, mode or armed state: anyone can send one
            v.unsigned_ignored += 1
            return
        with self._lock:
            if self._telemetry.feed(r) is None:
                return
            v.received_s = self.clock()
            if r.name == "COMMAND_ACK":
                v.acked_s = v.received_s

    def _request_rates(self, v: _Vehicle) -> None:
        """Ask for mission-time stream rates (SET_MESSAGE_INTERVAL), thrice after first contact."""
        if v.received_s is None or v.rate_requests >= 3 or self.clock() - v.rate_sent_s < 2.0:
            return
        v.rate_requests += 1
        v.rate_sent_s = self.clock()
        for mid, hz in MISSION_RATES_HZ.items():
            wall_hz = min(hz * self.speedup, MAX_RATE_HZ)
            self._send(v, mc.command_long(v.system_id, C.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid),
                                          1e6 / wall_hz))

    def tracks(self) -> dict[str, Track]:
        out = {}
        with self._lock:
            for v in self._v.values():
                s = self._telemetry.state(v.vehicle_id)
                if s.position_enu_m is None or v.received_s is None:
                    continue
                out[v.vehicle_id] = Track(
                    v.vehicle_id, s.position_enu_m, s.velocity_enu_m_s, dict(s.neighbours),
                    s.mode, s.armed, v.received_s,
                    {"time_s": s.time_boot_s, "gps_fix_type": float(s.fix_type),
                     "satellites": float(s.satellites),
                     "gps_glitch": float(s.gps_glitch), "pos_horiz_ratio": s.pos_horiz_ratio})
        return out

    def _denied(self, vehicle_id: str) -> dict[int, int]:
        """Commands whose latest COMMAND_ACK refused them: {command: MAV_RESULT}."""
        latest = dict(self._telemetry.acks[vehicle_id])
        return {cmd: res for cmd, res in latest.items() if res != C.MAV_RESULT_ACCEPTED}

    # -- sending ----------------------------------------------------------------------
    def _log(self, v: _Vehicle, direction: str, datagram: bytes) -> None:
        if self.spec.tap is not None and not self.spec.record(v.vehicle_id, direction, datagram):
            self._tap_failures += 1

    def _deliver(self, system_id: int, frame: bytes) -> bool:
        """Relay a ground station's verified frame, bytes unchanged, to UAV ``system_id``."""
        v = self._by_system.get(system_id)
        if v is None or not v.link.send(frame):
            return False
        self._log(v, "tx", frame)
        return True

    def _send(self, v: _Vehicle, msg: Any) -> None:
        """Encode and send as one step: the receive thread (heartbeats, rates) and the caller
        (setpoints, engage) share the signing stream, whose stamps must arrive increasing."""
        with v.send_lock:
            frame = v.codec.encode(msg, self.spec.unix())
            sent = v.link.send(frame)
        if sent:
            self._log(v, "tx", frame)

    def send_setpoint(self, vehicle_id: str, position_enu_m: Vec3) -> None:
        v = self._v[vehicle_id]
        ms = int((self.clock() - self._boot) * 1000)
        self._send(v, mc.setpoint_local_ned(v.system_id, position_enu_m, time_boot_ms=ms))

    def engage(self, vehicle_id: str) -> None:
        v = self._v[vehicle_id]
        with self._lock:
            if v.engage_sent_s is None:
                v.engage_sent_s = self.clock()
            s = self._telemetry.state(vehicle_id)
        if not s.armed:
            self._send(v, mc.command_long(v.system_id, C.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        if s.mode != Mode.OFFBOARD:
            main, sub = mc.PX4_MODES["OFFBOARD"]
            self._send(v, mc.command_long(v.system_id, C.MAV_CMD_DO_SET_MODE,
                                          float(C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main),
                                          float(sub)))

    def problems(self) -> list[str]:
        out = []
        now = self.clock()
        with self._lock:
            for v in self._v.values():
                c = v.codec.counters
                if c.rejected_bad_signature and not c.accepted:
                    out.append(f"{v.vehicle_id}: telemetry signature does not verify: wrong signing "
                               "key? (every frame refused; the vehicle will refuse our commands too)")
                if c.rejected_unsigned and self.key is not None and not c.accepted:
                    out.append(f"{v.vehicle_id}: vehicle sends unsigned frames but this planner "
                               "requires signing: is the simulator running with --no-signing?")
                if (v.engage_sent_s is not None and v.acked_s is None
                        and now - v.engage_sent_s > ACK_TIMEOUT_S and v.received_s is not None):
                    out.append(f"{v.vehicle_id}: no COMMAND_ACK to arm/offboard: commands are "
                               "being refused (signing required by the vehicle?)")
                denied = self._denied(v.vehicle_id)
                for key in [k for k in self._refused_since if k[0] == v.vehicle_id
                            and k[1] not in denied]:
                    del self._refused_since[key]  # accepted since: a retry went through
                for cmd, res in denied.items():
                    # a refusal the planner's next engage undoes (OFFBOARD denied after a
                    # stall of the setpoint stream) is no problem; one that lasts is
                    since = self._refused_since.setdefault((v.vehicle_id, cmd), now)
                    if now - since > ACK_TIMEOUT_S:
                        out.append(f"{v.vehicle_id}: command {cmd} refused with MAV_RESULT "
                                   f"{res} for over {ACK_TIMEOUT_S:g} s")
            if self._tap_failures:
                out.append(f"{self.team}: the recorder refused datagrams (a .tlog not written?)")
        return out


register_link("pymavlink", lambda spec, session: MavlinkTeamLink(spec))
