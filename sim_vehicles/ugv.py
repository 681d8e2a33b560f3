"""UGV simulator process: one Zenoh team of ground vehicles on ``swarm/<team>/**`` and ``sim/**``."""

from __future__ import annotations

import argparse
import threading
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from groundstation.protocol import keys
from groundstation.protocol.checks import MAX_RATIO, Refusals, screened
from groundstation.protocol.geodesy import enu_to_geodetic
from groundstation.protocol.payload import encode
from groundstation.protocol.swarm import Command, EstimatorReport, Setpoint, VehicleState
from groundstation.protocol.vocab import CommandKind, Mode
from groundstation.transport.zenoh_link import subscribe
from sim_vehicles.config import SimArgumentParser, SimConfig, add_common_flags, check_finite
from sim_vehicles.process import SimProcess, main_for
from sim_vehicles.vehicle import SimVehicle, vec3

PROG = "sim-vehicles ugv"
#: Upper bound of queued, unprocessed C2 samples (beyond it they are dropped, counted).
C2_INBOX_MAX = 20000
#: Mission Hz of each vehicle's estimator report (PX4 streams ESTIMATOR_STATUS at 1-2 Hz).
ESTIMATOR_RATE_HZ = 2.0


@dataclass(frozen=True, kw_only=True)
class UgvConfig(SimConfig):
    """The UGV simulator's settings: the shared ones plus its mission-time rates (Hz)."""

    TRANSPORT = "zenoh"

    rate_hz: float = 50.0
    state_rate_hz: float = 10.0
    beacon_rate_hz: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_finite("--rate-hz", self.rate_hz)
        check_finite("--state-rate-hz", self.state_rate_hz)
        check_finite("--beacon-rate-hz", self.beacon_rate_hz)

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        return super().kwargs_from_args(args) | dict(
            rate_hz=args.rate_hz, state_rate_hz=args.state_rate_hz,
            beacon_rate_hz=args.beacon_rate_hz)


def command(vehicle: SimVehicle, kind: CommandKind, t_s: float) -> bool:
    """Apply one ``cmd`` to ``vehicle`` at mission time ``t_s``; False when refused."""
    if kind == CommandKind.ARM:
        return vehicle.arm()
    if kind == CommandKind.DISARM:
        return vehicle.disarm()
    if kind == CommandKind.HOLD:
        return vehicle.hold()
    return vehicle.set_mode(Mode.OFFBOARD, t_s)


class UgvSim(SimProcess):
    """The UGV team: telemetry, setpoints, commands and liveliness on ``swarm/<team>/**``.

    Counters: ``dropped`` (a Counter by channel) the C2 samples not applied, ``refusals``
    (a :class:`~groundstation.protocol.checks.Refusals`, a Counter by reason) why each was
    refused: malformed, or not believed by :func:`~groundstation.protocol.checks.check`
    (a setpoint outside the mission's box: the robot keeps its last setpoint); the physics
    bus's are ``bus.refusals``.
    """

    PROG = PROG
    GROUND = True

    def __init__(self, config: UgvConfig) -> None:
        super().__init__(config)
        self.config: UgvConfig = config
        self.dropped: Counter[str] = Counter()
        self.refusals = Refusals(f"{PROG} {config.team}")
        self.box = config.mission.box()
        self.ignored = 0
        self.states_sent = 0
        self._next_state_t = -float("inf")
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        self._pubs: dict[str, Any] = {}
        self._estimator_pubs: dict[str, Any] = {}
        self._next_estimator_t = -float("inf")

    @property
    def tick_wall_s(self) -> float:
        return 1.0 / (self.config.rate_hz * self.config.speedup)

    def bus_options(self) -> dict[str, Any]:
        return {"beacon_rate_hz": self.config.beacon_rate_hz, "box": self.box}

    def open_c2(self) -> None:
        s, team = self.session, self.config.team
        self._pubs = {v: s.declare_publisher(keys.state_key(team, v)) for v in self.vehicles}
        self._estimator_pubs = {v: s.declare_publisher(keys.estimator_key(team, v))
                                for v, vehicle in self.vehicles.items()
                                if vehicle.estimator is not None}
        self._declared = [
            *self._pubs.values(), *self._estimator_pubs.values(),
            subscribe(s, keys.team_channel(team, keys.SETPOINT), self._enqueue),
            subscribe(s, keys.team_channel(team, keys.CMD), self._enqueue),
            *(s.liveliness().declare_token(keys.vehicle_key(team, v)) for v in self.vehicles)]

    def close_c2(self) -> None:
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []

    def _enqueue(self, key: str, payload: bytes) -> None:  # Zenoh thread
        if len(self._inbox) >= C2_INBOX_MAX:
            with self._lock:
                self.dropped["overflow"] += 1
            return
        self._inbox.append((key, payload))

    @property
    def dropped_total(self) -> int:
        bus = 0 if self.bus is None else self.bus.dropped
        with self._lock:
            return sum(self.dropped.values()) + bus

    def wait_c2(self, timeout_wall_s: float) -> None:
        self.stop.wait(timeout_wall_s)
        self.handle_c2(self.clock.now_s())

    def handle_c2(self, t_s: float) -> None:
        """Apply queued setpoints and commands at receipt time ``t_s``."""
        while self._inbox:
            key, payload = self._inbox.popleft()
            _, vid, kind = keys.parse_vehicle_key(key) or ("", "", "")
            vehicle = self.vehicles.get(vid)
            if vehicle is None:
                self.ignored += 1
                continue
            if not self.c2.keep_in():
                continue
            msg, why, detail = screened(Setpoint if kind == keys.SETPOINT else Command, key,
                                        payload, self.box)
            if why is not None:
                self.refusals.refuse(key, why, detail)
                with self._lock:
                    self.dropped[kind] += 1
            elif isinstance(msg, Setpoint):
                vehicle.set_setpoint(msg.position_enu_m, t_s)
            else:
                command(vehicle, CommandKind(msg.command), t_s)

    def state(self, vehicle: SimVehicle, t_s: float) -> VehicleState:
        assert self.bus is not None
        o = self.config.mission.origin
        nav = vehicle.nav_position_enu_m
        lat, lon, alt = enu_to_geodetic(nav, o.lat_deg, o.lon_deg, o.alt_m)
        fix = vehicle.fix
        return VehicleState(
            vehicle.vehicle_id, vehicle.team, float(t_s), vec3(nav), lat, lon, alt,
            vec3(vehicle.velocity_enu_m_s), fix.fix_type, fix.satellites, fix.hdop,
            self.bus.neighbours(vehicle.vehicle_id, t_s), Mode(vehicle.mode),
            vehicle.armed, self.dropped_total)

    def estimator_report(self, vehicle: SimVehicle, t_s: float) -> EstimatorReport | None:
        """What ``vehicle``'s estimator says of its fix (None without an estimator)."""
        st = vehicle.estimator_status()
        if st is None:
            return None
        return EstimatorReport(vehicle.vehicle_id, vehicle.team, float(t_s), vehicle.gps_glitch(),
                               min(st.pos_horiz_ratio, MAX_RATIO), min(st.pos_vert_ratio, MAX_RATIO),
                               min(st.pos_horiz_accuracy_m, MAX_RATIO))

    def on_tick(self, t_s: float, wall_s: float) -> None:
        if self._estimator_pubs and t_s >= self._next_estimator_t:
            self._next_estimator_t = max(self._next_estimator_t + 1.0 / ESTIMATOR_RATE_HZ, t_s)
            for vid, pub in self._estimator_pubs.items():
                report = self.estimator_report(self.vehicles[vid], t_s)
                if report is not None and self.c2.keep_out([vid]):
                    pub.put(encode(report, validate=False))
        if t_s < self._next_state_t:
            return
        self._next_state_t = max(self._next_state_t + 1.0 / self.config.state_rate_hz, t_s)
        for vid, vehicle in self.vehicles.items():
            if not self.c2.keep_out([vid]):
                continue
            self._pubs[vid].put(encode(self.state(vehicle, t_s), validate=False))
            self.states_sent += 1

    def summary_facts(self) -> list[str]:
        by_kind = self.dropped | Counter(
            {keys.sim_key(k, "*"): n for k, n in (self.bus.dropped_by_kind if self.bus else {}).items()})
        detail = ", ".join(f"{k} {n}" for k, n in sorted(by_kind.items())) or "none"
        return [f"sent {self.states_sent} states",
                f"dropped {self.dropped_total} malformed payloads ({detail})",
                f"ignored {self.ignored} for unknown vehicles",
                *(f"refused {n}: {why}" for why, n in sorted(
                    (self.refusals.copy() + (self.bus.refusals.copy() if self.bus else Counter()))
                    .items()))]


def parser() -> argparse.ArgumentParser:
    p = SimArgumentParser(
        prog=PROG, description="Simulate a Zenoh team of ground vehicles (UGVs): telemetry on "
        f"{keys.state_key('<team>', '<id>')}, setpoints and commands on .../setpoint and .../cmd, "
        "the physics bus on sim/**. Stops on SIGINT/SIGTERM. See docs/sim_ugv.md.")
    add_common_flags(p, team_help="team to host (default: the mission's Zenoh team)",
                     c2_loss_help="probability of losing each C2 packet, both ways (default 0)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="physics rate (mission time)")
    p.add_argument("--state-rate-hz", type=float, default=10.0,
                   help="telemetry rate per vehicle (mission time)")
    p.add_argument("--beacon-rate-hz", type=float, default=5.0,
                   help="radio beacon rate per vehicle (mission time)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``sim-vehicles ugv``: run the UGV simulator until signalled; 2 on bad input."""
    return main_for(PROG, parser(), UgvConfig.from_args, lambda c: UgvSim(c).run(), argv)
