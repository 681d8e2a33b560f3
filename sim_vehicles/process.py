"""SimProcess: what every simulator process shares (session, signals, tick loop, C2 loss, team, summary)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar

import numpy as np

from groundstation.mission import Mission
from groundstation.protocol.clock import PENDING_T0_LEAD_S, MissionClock
from groundstation.security import Scope, SecurityError, session_security
from groundstation.transport.zenoh_link import ZenohLinkError, listen_locators, open_session
from sim_vehicles.bus import PhysicsBus
from sim_vehicles.config import SimConfig
from sim_vehicles.drill_start import DrillStart
from sim_vehicles.estimator import EstimatorParams
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.radio import drop
from sim_vehicles.report import JsonFile
from sim_vehicles.vehicle import SETPOINT_TIMEOUT_S, SimVehicle

#: Mission seconds of the longest physics sub-step, and the most sub-steps per tick.
MAX_STEP_S = 0.1
MAX_SUBSTEPS = 20
log = logging.getLogger(__name__)


def build_vehicles(mission: Mission, team: str, *, ground: bool,
                   setpoint_timeout_s: float = SETPOINT_TIMEOUT_S,
                   estimator: bool = False) -> dict[str, SimVehicle]:
    """The team's vehicles at their mission start positions (``ground``: on z = 0).

    ``setpoint_timeout_s`` is the offboard-loss timeout in mission seconds; a UAV's
    takeoff altitude is the middle of the team's altitude band; ``estimator``: each
    navigates on an :class:`~sim_vehicles.estimator.Estimator` (EKF2's defaults).
    """
    t = mission.team(team)
    limits = KinematicLimits(t.max_speed_m_s, t.max_accel_m_s2)
    takeoff_alt_m = sum(t.altitude_m) / 2
    return {vid: SimVehicle(vid, t.name, pos, limits, GnssReceiver(noise_m=t.gnss_noise_m),
                            ground=ground, setpoint_timeout_s=setpoint_timeout_s,
                            takeoff_alt_m=takeoff_alt_m,
                            estimator=EstimatorParams() if estimator else None)
            for vid, pos in zip(t.vehicle_ids, t.positions_enu_m, strict=True)}


class C2Loss:
    """Loses each C2 packet with probability ``p``, both ways, like a lossy radio; counts all.

    ``passed_in``/``lost_in`` count incoming packets (datagrams, samples),
    ``passed_out``/``lost_out`` outgoing ones (frames, samples).
    """

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self.p, self.rng = float(p), rng
        self.passed_in = self.lost_in = self.passed_out = self.lost_out = 0

    def keep_in(self) -> bool:
        """Whether one incoming packet survives."""
        if drop(self.rng, self.p):
            self.lost_in += 1
            return False
        self.passed_in += 1
        return True

    def keep_out(self, packets: list[Any]) -> list[Any]:
        """The outgoing ``packets`` that survive."""
        kept = [f for f in packets if not drop(self.rng, self.p)]
        self.lost_out += len(packets) - len(kept)
        self.passed_out += len(kept)
        return kept

    @property
    def seen_in(self) -> int:
        return self.passed_in + self.lost_in

    @property
    def seen_out(self) -> int:
        return self.passed_out + self.lost_out


class SimProcess:
    """One simulator process: Zenoh session, physics bus, signals, tick loop, exit summary.

    Subclasses host vehicles over their own C2 (:meth:`build_vehicles`; an adversary
    hosts none) and fill in the hooks:
    :meth:`open_c2` / :meth:`close_c2` (sockets, publishers), :meth:`wait_c2`
    (wait up to a wall timeout for C2 input and apply it), :meth:`on_tick` (after
    physics and the bus, at mission time ``t_s``: telemetry), :meth:`banner` (the
    start-up line after ``zenoh listening on ...``) and :meth:`summary_lines`
    (what to say at exit). :meth:`run` drives them; it returns the exit code. With
    ``t0_from_drill``, :meth:`ready` and :meth:`rebase` serve its :class:`DrillStart`.
    """

    PROG: ClassVar[str] = "sim-vehicles"
    #: Whether the hosted vehicles are on the ground (z = 0).
    GROUND: ClassVar[bool] = True

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.stop = threading.Event()
        t0 = time.time() + PENDING_T0_LEAD_S if config.t0_from_drill else config.t0_wall
        self.clock = MissionClock(config.speedup, t0, sleep=self.stop.wait)
        self.drill: DrillStart | None = None
        self.listened_s = 0.0  # mission seconds ticked: how long the radios have listened
        self.rng = np.random.default_rng(config.seed)  # GNSS noise
        self.c2_rng = np.random.default_rng([config.seed, 2])  # C2 loss
        self.radio_rng = np.random.default_rng([config.seed, 3])  # link quality noise
        self.c2 = C2Loss(config.c2_loss, self.c2_rng)
        self.vehicles = self.build_vehicles()
        self.session: Any = None
        self.bus: PhysicsBus | None = None
        self._counts: Counter[str] = Counter()
        self._report = JsonFile(config.report) if config.report is not None else None

    # --- hooks ---------------------------------------------------------------------------

    def build_vehicles(self) -> dict[str, SimVehicle]:
        """The hosted vehicles (default: the config's team; an adversary hosts none)."""
        c = self.config
        return build_vehicles(c.mission, c.team, ground=self.GROUND,
                              setpoint_timeout_s=c.setpoint_timeout_s,
                              estimator=getattr(c, "estimator", False))

    @property
    def tick_wall_s(self) -> float:
        """Wall seconds between physics ticks."""
        return 0.02

    def bus_options(self) -> dict[str, Any]:
        """Keyword options of this process's :class:`PhysicsBus`."""
        return {}

    def open_c2(self) -> None:
        """Open the vehicles' C2 (after the session and the bus exist)."""

    def close_c2(self) -> None:
        """Close what :meth:`open_c2` opened (also after a failed start)."""

    def wait_c2(self, timeout_wall_s: float) -> None:
        """Wait up to ``timeout_wall_s`` for C2 input and apply it (default: just wait)."""
        self.stop.wait(timeout_wall_s)

    def on_tick(self, t_s: float, wall_s: float) -> None:
        """After the vehicles and the bus moved to mission time ``t_s`` (wall ``wall_s``)."""

    def banner(self) -> str:
        return f"{self.PROG}: team {self.config.team}: {', '.join(self.vehicles)}; " \
               f"speedup {self.config.speedup}"

    def summary_facts(self) -> list[str]:
        """Clauses appended to the ``stopped at mission t`` line."""
        return []

    def summary_lines(self) -> list[str]:
        """Further exit lines (e.g. one per vehicle)."""
        return []

    def c2_losses(self) -> Iterable[C2Loss]:
        return (self.c2,)

    def security_counts(self) -> dict[str, int]:
        """The ``security`` counters of the report: what :meth:`count` counted and, by
        reason, the payloads the process and its physics bus refused (``refused <reason>``;
        subclasses add their own)."""
        out = dict(self._counts)
        for source in (getattr(self, "refusals", None), getattr(self.bus, "refusals", None)):
            for reason, n in (source or {}).items():
                out[f"refused {reason}"] = out.get(f"refused {reason}", 0) + int(n)
        return out

    # --- the report ------------------------------------------------------------------------

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to the report's ``security`` counter ``name`` (refusals, drops)."""
        self._counts[name] += n

    def write_report(self, force: bool = False) -> None:
        """Write ``{"security": {counter: N}}`` to ``--report`` (at most once a second unless
        ``force``: at exit); nothing without the flag."""
        if self._report is not None and (force or self._report.due()):
            self._report.write({"security": {k: int(v) for k, v in
                                             sorted(self.security_counts().items())}}, force)

    def ready(self) -> bool:
        """Whether the process is ready for the drill, checked after each tick (default: its
        session, bus and C2 are open and its radios have listened for a whole neighbour
        window, so the tables its telemetry reports miss no neighbour that is on the air)."""
        return self.bus is not None and self.listened_s >= self.bus.neighbour_window_s

    def rebase(self, jump_s: float) -> None:
        """The mission clock jumped by ``jump_s`` (the drill's adopted): shift what is kept in
        mission time (vehicles, bus; subclasses add their own)."""
        for v in self.vehicles.values():
            v.rebase(jump_s)
        if self.bus is not None:
            self.bus.rebase(jump_s)

    @property
    def clock_pending(self) -> bool:
        """Whether the process still waits for the drill's clock."""
        return self.drill is not None and self.drill.pending

    # --- the process -------------------------------------------------------------------------

    def run(self) -> int:
        """Run until SIGINT/SIGTERM (or ``duration_s``), print the summary; returns 0.

        Raises OSError or ZenohLinkError when a socket or the session cannot be opened.
        """
        previous = {s: signal.signal(s, lambda *_: self.stop.set())
                    for s in (signal.SIGINT, signal.SIGTERM)}
        t_s = self.clock.now_s()
        c = self.config
        try:
            said: list[str] = []  # a warning goes after the start-up lines others wait for
            sec = session_security(c.role, c.security_dir, said.append, Scope.of(c.mission.teams))
            self.session = open_session(c.zenoh_listen or None, c.zenoh_connect or None, c.zenoh_mode, sec)
            self.bus = PhysicsBus(self.session, self.vehicles, c.mission.links, self.clock,
                                  quality_noise=c.mission.radio.quality_noise,
                                  rng=self.radio_rng, **self.bus_options())
            self.open_c2()
            if c.t0_from_drill:
                self.drill = DrillStart(self.session, c.role, c.ready_name, self.clock,
                                        self.PROG, self.ready, self.rebase)
            print(f"zenoh listening on {' '.join(listen_locators(self.session))}", flush=True)
            print(self.banner(), flush=True)
            for w in said:
                log.warning(w)
            t_s = self.loop()
        finally:
            self.close_c2()
            self.write_report(force=True)
            if self.drill is not None:
                self.drill.close()
            if self.bus is not None:
                self.bus.close()
            if self.session is not None:
                self.session.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
        for line in self.summary(t_s):
            print(line, flush=True)
        return 0

    def loop(self) -> float:
        """Tick every :attr:`tick_wall_s` until stopped; returns the last mission time."""
        assert self.bus is not None
        period = self.tick_wall_s
        t_prev = self.clock.now_s()
        next_tick = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now < next_tick:
                self.wait_c2(next_tick - now)
                continue
            if now - next_tick > period:  # behind (many vehicles, a busy host): a loop that
                self.wait_c2(0.0)  # only ticks would never read C2 and miss every command
            next_tick = max(next_tick + period, now - period)
            if self.drill is not None:
                t_prev += self.drill.adopt()
            t = self.clock.now_s()
            self.listened_s += max(0.0, t - t_prev)
            self.step(t_prev, t)
            self.bus.publish(t)
            self.on_tick(t, now)
            self.write_report()
            if self.drill is not None:
                self.drill.announce()
            t_prev = t
            if self.config.duration_s is not None and t >= self.config.duration_s:
                break
        return t_prev

    def step(self, t_prev: float, t: float) -> None:
        """Move every vehicle from ``t_prev`` to ``t`` in sub-steps of at most MAX_STEP_S."""
        assert self.bus is not None
        dt = max(t - t_prev, 0.0)
        n = min(MAX_SUBSTEPS, max(1, math.ceil(dt / MAX_STEP_S)))
        for i in range(1, n + 1):
            ti = t_prev + dt * i / n
            for vid, v in self.vehicles.items():
                v.tick(ti, dt / n, self.rng, self.bus.counterfeit_for(vid, ti))

    def summary(self, t_s: float) -> list[str]:
        """The exit lines: where the mission clock stopped, C2 losses, the subclass's lines."""
        facts = "".join(f"; {f}" for f in self.summary_facts())
        lines = [f"{self.PROG}: stopped at mission t = {t_s:.2f} s{facts}"]
        if self.config.c2_loss > 0:
            losses = list(self.c2_losses())
            lost_in, seen_in = sum(x.lost_in for x in losses), sum(x.seen_in for x in losses)
            lost_out, seen_out = sum(x.lost_out for x in losses), sum(x.seen_out for x in losses)
            lines.append(f"{self.PROG}: c2 loss {self.config.c2_loss}: lost {lost_in} of "
                         f"{seen_in} in, {lost_out} of {seen_out} out")
        return lines + self.summary_lines()


def main_for(prog: str, parser: argparse.ArgumentParser,
             config_of: Callable[[argparse.Namespace], SimConfig],
             run: Callable[[SimConfig], int], argv: Sequence[str] | None) -> int:
    """Parse ``argv``, build the config, run; bad input is one line on stderr and exit 2."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad flag (2, one line printed)
        return int(exc.code or 0)
    try:
        config = config_of(args)
    except ValueError as exc:  # SimConfigError, MissionError, SigningKeyError, ...
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return run(config)
    except (OSError, ZenohLinkError, SecurityError) as exc:  # a port taken, a bad endpoint
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
