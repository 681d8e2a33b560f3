"""UGV simulator process: one Zenoh team of ground vehicles on ``swarm/<team>/**`` and ``sim/**``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.mission import Mission, MissionError, load_mission
from groundstation.protocol import keys
from groundstation.protocol.clock import MissionClock
from groundstation.protocol.geodesy import enu_to_geodetic
from groundstation.protocol.payload import PayloadError, decode, encode
from groundstation.protocol.swarm import Command, Setpoint, VehicleState
from groundstation.transport.zenoh_link import (
    ZenohLinkError,
    listen_locators,
    open_session,
    subscribe,
)
from sim_vehicles.bus import PhysicsBus
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.radio import drop
from sim_vehicles.vehicle import Mode, SimVehicle

PROG = "sim-vehicles ugv"
#: The longest physics step taken when the process falls behind (mission s).
MAX_DT_S = 0.1
#: Upper bound of queued, unprocessed C2 samples (beyond it they are dropped, counted).
C2_INBOX_MAX = 20000


@dataclass(frozen=True)
class UgvConfig:
    """Settings of one UGV simulator process, from its flags (the mission gives the vehicles)."""

    mission_path: str
    team: str | None = None
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    speedup: float = 1.0
    rate_hz: float = 50.0
    state_rate_hz: float = 10.0
    beacon_rate_hz: float = 5.0
    seed: int = 0
    c2_loss: float = 0.0
    setpoint_timeout_s: float = 1.0
    zenoh_mode: str = "peer"
    duration_s: float | None = None
    t0_wall: float | None = None


def build_vehicles(mission: Mission, team_name: str,
                   setpoint_timeout_s: float = 1.0) -> dict[str, SimVehicle]:
    """The team's vehicles at their mission start positions, on the ground (z = 0)."""
    team = mission.team(team_name)
    limits = KinematicLimits(team.max_speed_m_s, team.max_accel_m_s2)
    return {vid: SimVehicle(vid, team.name, pos, limits, GnssReceiver(team.gnss_noise_m),
                            ground=True, setpoint_timeout_s=setpoint_timeout_s)
            for vid, pos in zip(team.vehicle_ids, team.positions_enu_m, strict=True)}


def pick_team(mission: Mission, team: str | None) -> str:
    """The requested team, or the mission's first Zenoh team; MissionError otherwise."""
    if team is None:
        for t in mission.teams:
            if t.transport == "zenoh":
                return t.name
        raise MissionError(f"{mission.source}: teams: no team with transport = 'zenoh'")
    t = mission.team(team)
    if t.transport != "zenoh":
        raise MissionError(f"{mission.source}: teams ({team}).transport: is {t.transport!r}; "
                           "the UGV simulator hosts Zenoh teams")
    return t.name


class UgvSim:
    """The simulator loop of one team; :func:`run` wires it to a session and signals."""

    def __init__(self, config: UgvConfig, mission: Mission, team: str, session,
                 stop: threading.Event) -> None:
        self.config = config
        self.mission = mission
        self.team = team
        self.session = session
        self.stop = stop
        self.clock = MissionClock(config.speedup, config.t0_wall,
                                  sleep=lambda s: stop.wait(s))
        self.rng = np.random.default_rng(config.seed)
        self.vehicles = build_vehicles(mission, team, config.setpoint_timeout_s)
        self.bus = PhysicsBus(session, self.vehicles, mission.links, self.clock,
                              beacon_rate_hz=config.beacon_rate_hz)
        self.dropped: Counter[str] = Counter()
        self.ignored = 0
        self.states_sent = 0
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._lock = threading.Lock()
        self._pubs = {v: session.declare_publisher(keys.state_key(team, v)) for v in self.vehicles}
        self._subs = [subscribe(session, keys.team_channel(team, keys.SETPOINT), self._enqueue),
                      subscribe(session, keys.team_channel(team, keys.CMD), self._enqueue)]
        self._tokens = [session.liveliness().declare_token(keys.vehicle_key(team, v))
                        for v in self.vehicles]

    def _enqueue(self, key: str, payload: bytes) -> None:
        if len(self._inbox) >= C2_INBOX_MAX:
            with self._lock:
                self.dropped["overflow"] += 1
            return
        self._inbox.append((key, payload))

    @property
    def dropped_total(self) -> int:
        with self._lock:
            return sum(self.dropped.values()) + self.bus.dropped

    def handle_c2(self, t_s: float) -> None:
        """Apply queued setpoints and commands at receipt time ``t_s``."""
        while self._inbox:
            key, payload = self._inbox.popleft()
            _, vid, kind = keys.parse_vehicle_key(key) or ("", "", "")
            vehicle = self.vehicles.get(vid)
            if vehicle is None:
                self.ignored += 1
                continue
            if drop(self.rng, self.config.c2_loss):
                continue
            try:
                if kind == keys.SETPOINT:
                    vehicle.set_setpoint(decode(Setpoint, payload).position_enu_m, t_s)
                else:
                    self.command(vehicle, decode(Command, payload).command, t_s)
            except PayloadError:
                with self._lock:
                    self.dropped[kind] += 1

    @staticmethod
    def command(vehicle: SimVehicle, command: str, t_s: float) -> bool:
        if command == "arm":
            return vehicle.arm()
        if command == "disarm":
            return vehicle.disarm()
        if command == "hold":
            return vehicle.hold()
        return vehicle.set_mode(Mode.OFFBOARD, t_s)

    def state(self, vehicle: SimVehicle, t_s: float) -> VehicleState:
        o = self.mission.origin
        nav = vehicle.nav_position_enu_m
        lat, lon, alt = enu_to_geodetic(nav, o.lat_deg, o.lon_deg, o.alt_m)
        fix = vehicle.fix
        return VehicleState(
            vehicle.vehicle_id, vehicle.team, float(t_s), _vec(nav), lat, lon, alt,
            _vec(vehicle.velocity_enu_m_s), fix.fix_type, fix.satellites, fix.hdop,
            self.bus.neighbours(vehicle.vehicle_id, t_s), str(vehicle.mode),
            vehicle.armed, self.dropped_total)

    def publish_states(self, t_s: float) -> None:
        for vid, vehicle in self.vehicles.items():
            if drop(self.rng, self.config.c2_loss):
                continue
            self._pubs[vid].put(encode(self.state(vehicle, t_s), validate=False))
            self.states_sent += 1

    def loop(self) -> float:
        """Run until ``stop`` is set (or ``duration_s``); returns the final mission time."""
        period = 1.0 / self.config.rate_hz
        state_period = 1.0 / self.config.state_rate_hz
        t_prev = self.clock.now_s()
        next_state = t_prev
        while not self.stop.is_set():
            t = self.clock.sleep_until(t_prev + period)
            if self.stop.is_set():
                break
            dt = min(max(t - t_prev, 0.0), MAX_DT_S)
            self.handle_c2(t)
            for vid, vehicle in self.vehicles.items():
                vehicle.tick(t, dt, self.rng, self.bus.counterfeit_for(vid, t))
            self.bus.publish(t)
            if t >= next_state:
                next_state = max(next_state + state_period, t)
                self.publish_states(t)
            t_prev = t
            if self.config.duration_s is not None and t >= self.config.duration_s:
                break
        return t_prev

    def close(self) -> None:
        for tok in self._tokens:
            tok.undeclare()
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self.bus.close()

    def summary(self, t_s: float) -> str:
        kinds = dict(self.dropped) | {keys.sim_key(k, "*"): n for k, n in self.bus.dropped_by_kind.items()}
        detail = ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) or "none"
        return (f"{PROG}: stopped at mission t = {t_s:.2f} s; sent {self.states_sent} states; "
                f"dropped {self.dropped_total} malformed payloads ({detail}); "
                f"ignored {self.ignored} for unknown vehicles")


def run(config: UgvConfig) -> int:
    """Run the simulator until SIGINT/SIGTERM (or ``duration_s``); exit code 0, 1 or 2."""
    if not (config.speedup > 0 and config.rate_hz > 0 and config.state_rate_hz > 0
            and config.beacon_rate_hz > 0 and 0.0 <= config.c2_loss <= 1.0
            and config.setpoint_timeout_s > 0
            and (config.t0_wall is None or math.isfinite(config.t0_wall))):
        print(f"{PROG}: error: --speedup, --rate-hz, --state-rate-hz, --beacon-rate-hz and "
              "--setpoint-timeout must be > 0, --c2-loss in [0, 1], --t0-wall finite",
              file=sys.stderr)
        return 2
    try:
        mission = load_mission(config.mission_path)
        team = pick_team(mission, config.team)
    except MissionError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        session = open_session(config.zenoh_listen, config.zenoh_connect, config.zenoh_mode)
    except ZenohLinkError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        _restore(previous)
        return 1
    sim = None
    try:
        sim = UgvSim(config, mission, team, session, stop)
        print(f"zenoh listening on {' '.join(listen_locators(session))}", flush=True)
        print(f"{PROG}: team {team}: {', '.join(sim.vehicles)}; speedup {config.speedup}",
              flush=True)
        t = sim.loop()
        print(sim.summary(t), file=sys.stderr, flush=True)
    finally:
        if sim is not None:
            sim.close()
        session.close()
        _restore(previous)
    return 0


def _restore(previous: dict) -> None:
    for s, handler in previous.items():
        signal.signal(s, handler)


def _vec(a: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in np.asarray(a, dtype=float))
    return (x, y, z)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Simulate a Zenoh team of ground vehicles (UGVs): telemetry on "
        f"{keys.state_key('<team>', '<id>')}, setpoints and commands on .../setpoint and .../cmd, "
        "the physics bus on sim/**. Stops on SIGINT/SIGTERM. See docs/sim_ugv.md.")
    p.add_argument("mission", help="mission TOML file")
    p.add_argument("--team", help="team to host (default: the mission's Zenoh team)")
    p.add_argument("--zenoh-connect", action="extend", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-listen", action="extend", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:0, "
                        "a free port, printed at start-up)")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                   help="peer (default, no router) or client of a zenohd router in --zenoh-connect")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="mission seconds per wall second, as for every drill process")
    p.add_argument("--rate-hz", type=float, default=50.0, help="physics rate (mission time)")
    p.add_argument("--state-rate-hz", type=float, default=10.0,
                   help="telemetry rate per vehicle (mission time)")
    p.add_argument("--beacon-rate-hz", type=float, default=5.0,
                   help="radio beacon rate per vehicle (mission time)")
    p.add_argument("--seed", type=int, default=0, help="seed of the GNSS noise and C2 loss")
    p.add_argument("--c2-loss", type=float, default=0.0,
                   help="probability of losing each C2 packet, both ways (default 0)")
    p.add_argument("--setpoint-timeout", type=float, default=1.0, metavar="S",
                   help="offboard setpoint loss time before HOLD (PX4 COM_OF_LOSS_T)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many mission seconds (default: run until signalled)")
    p.add_argument("--t0-wall", type=float, default=None, metavar="T",
                   help="Unix time (seconds) of mission time 0, shared by every drill process "
                        "(NTP-synchronised hosts); default: now")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and :func:`run`; returns the exit code."""
    try:
        a = parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run(UgvConfig(
        mission_path=a.mission, team=a.team, zenoh_connect=tuple(a.zenoh_connect),
        zenoh_listen=tuple(a.zenoh_listen), speedup=a.speedup, rate_hz=a.rate_hz,
        state_rate_hz=a.state_rate_hz, beacon_rate_hz=a.beacon_rate_hz, seed=a.seed,
        c2_loss=a.c2_loss, setpoint_timeout_s=a.setpoint_timeout, duration_s=a.duration,
        t0_wall=a.t0_wall, zenoh_mode=a.zenoh_mode))


if __name__ == "__main__":
    sys.exit(main())
