"""What the spoofer and the jammer share: the attack window on the mission clock, what an
adversary sees (TRUE positions on ``sim/truth/*``, the unencrypted picture), the reports."""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from groundstation.mission import load_mission
from groundstation.protocol import keys
from groundstation.protocol.payload import PayloadError, decode, encode
from groundstation.protocol.picture import PlanRecord
from groundstation.protocol.sim import AdversaryReport, Truth
from groundstation.protocol.vocab import AdversaryAction, Vec3
from groundstation.transport.zenoh_link import subscribe
from sim_vehicles.adversary.target import TargetError, true_positions
from sim_vehicles.config import SimArgumentParser, SimConfig, SimConfigError, add_common_flags, check_finite
from sim_vehicles.process import SimProcess
from sim_vehicles.vehicle import SimVehicle

log = logging.getLogger(__name__)

#: Mission seconds between two attack signals, and how long each stays in force: a killed
#: adversary's signal lapses by itself within LEASE_S.
SIGNAL_PERIOD_S = 0.2
LEASE_S = 1.0
#: Mission seconds between two reports on sim/adversary/<source> while active.
REPORT_PERIOD_S = 0.5
#: Physics-free tick rate of an adversary process (mission Hz).
TICK_HZ = 20.0


@dataclass(frozen=True, kw_only=True)
class AdversaryConfig(SimConfig):
    """The shared flags of an adversary (no team, no C2) plus its attack window.

    Update ``k`` (1-based) is mission time [(k-1) slot_s, k slot_s): the attack is in
    force from ``(start_update - 1) slot_s`` for ``duration_updates`` slots (None: until
    the process is stopped). ``name`` is its source name on the bus.
    """

    TRANSPORT: ClassVar[str] = ""

    team: str = ""
    name: str = "adversary"
    start_update: int = 1
    duration_updates: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.name or "/" in self.name or "*" in self.name:
            raise SimConfigError(f"--name must be a non-empty key segment, got {self.name!r}")
        check_finite("--start-update", self.start_update)
        check_finite("--duration-updates", self.duration_updates, optional=True)

    @property
    def ready_name(self) -> str:
        return self.name

    @property
    def start_t_s(self) -> float:
        return (self.start_update - 1) * self.mission.game.slot_s

    @property
    def end_t_s(self) -> float | None:
        if self.duration_updates is None:
            return None
        return (self.start_update - 1 + self.duration_updates) * self.mission.game.slot_s

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        return dict(mission=load_mission(args.mission), speedup=args.speedup,
                    t0_wall=args.t0_wall, t0_from_drill=args.t0_from_drill,
                    zenoh_connect=tuple(args.zenoh_connect),
                    zenoh_listen=tuple(args.zenoh_listen), zenoh_mode=args.zenoh_mode,
                    seed=args.seed, duration_s=args.duration, name=args.name,
                    start_update=args.start_update, duration_updates=args.duration_updates)


def adversary_parser(prog: str, name: str, what: str, on_signal: str) -> argparse.ArgumentParser:
    """An adversary's parser: its ``--help`` says ``what`` it does (from the TRUE positions
    on ``sim/truth``: its target), where it reports and what it undoes first ``on_signal``; with the
    shared flags (without team and C2) and the attack window's."""
    p = SimArgumentParser(
        prog=prog, description=f"{what}, chosen from the TRUE positions on "
        f"{keys.sim_channel(keys.TRUTH)}; reports on {keys.adversary_key('<name>')}. Exits when "
        f"its window ends; on SIGINT/SIGTERM {on_signal}. See docs/adversary.md.")
    add_common_flags(p, vehicles=False)
    p.add_argument("--name", default=name,
                   help=f"source name on the bus: sim/.../{name} (default %(default)s)")
    p.add_argument("--start-update", type=int, default=1, metavar="K",
                   help="first update of the attack (1-based; update k is mission time "
                        "[(k-1) slot_s, k slot_s); default 1)")
    p.add_argument("--duration-updates", type=int, default=None, metavar="N",
                   help="updates the attack lasts (default: until stopped)")
    return p


class AdversaryProcess(SimProcess):
    """An adversary: hosts no vehicles, listens to ``sim/truth/*`` and ``picture/*/plan``.

    Subclasses set :attr:`ACTION`, and implement :meth:`choose` (targets at the start,
    from TRUE positions), :meth:`attack` (publish the signal, every SIGNAL_PERIOD_S),
    :meth:`release` (publish its end) and :meth:`strategy`. The process exits when
    the window ends; on SIGINT/SIGTERM it releases first.
    """

    ACTION: ClassVar[AdversaryAction]

    def __init__(self, config: AdversaryConfig) -> None:
        super().__init__(config)
        self.config: AdversaryConfig = config
        self.truth: dict[str, Vec3] = {}
        #: per vehicle, the (t_s, k) and position of the latest plan record that moved it
        self.setpoints: dict[str, tuple[tuple[float, int], Vec3]] = {}
        self.targets: tuple[str, ...] = ()
        self.since_t_s: float | None = None
        self.until_t_s: float | None = None
        self.signals = self.reports = 0
        self._next_signal_t = self._next_report_t = -np.inf
        self._new_plan = False  # a plan moved a target since the last signal: signal at once
        self.dropped = 0  # malformed samples seen on sim/truth/* and picture/*/plan
        self._waiting_said = self._skew_said = self._synced = False
        self.skew_s = 0.0  # the simulators' mission time minus ours, from the latest truth
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        self._report_pub: Any = None

    def build_vehicles(self) -> dict[str, SimVehicle]:
        return {}

    @property
    def tick_wall_s(self) -> float:
        return 1.0 / (TICK_HZ * self.config.speedup)

    @property
    def active(self) -> bool:
        return self.since_t_s is not None and self.until_t_s is None

    # --- what an adversary sees (Zenoh threads) ------------------------------------------

    def _decoded(self, cls: type, payload: bytes) -> Any:
        """The payload, or None for a malformed one (dropped and counted)."""
        try:
            return decode(cls, payload)
        except PayloadError:
            with self._lock:
                self.dropped += 1
            return None

    def _on_truth(self, key: str, payload: bytes) -> None:
        if (t := self._decoded(Truth, payload)) is None:
            return
        with self._lock:
            self.truth[t.vehicle_id] = t.position_enu_m
            self.skew_s = t.t_s - self.clock.now_s()

    def _on_plan(self, key: str, payload: bytes) -> None:
        if (p := self._decoded(PlanRecord, payload)) is None:
            return
        with self._lock:
            for v, target in p.setpoints.items():  # a plan without v told v nothing new
                old = self.setpoints.get(v)
                if old is None or (p.t_s, p.k) >= old[0]:
                    self.setpoints[v] = ((p.t_s, p.k), target)
                    self._new_plan = self._new_plan or v in self.targets

    def latest_setpoint(self, vehicle_id: str) -> Vec3 | None:
        """Where the picture last told ``vehicle_id`` to go (None: no plan moved it yet);
        plans that leave it out (e.g. once its planner froze it) do not change it."""
        with self._lock:
            found = self.setpoints.get(vehicle_id)
        return None if found is None else found[1]

    def true_position(self, vehicle_id: str) -> np.ndarray:
        with self._lock:
            return np.array(self.truth[vehicle_id], dtype=float)

    # --- hooks of SimProcess ---------------------------------------------------------------

    def open_c2(self) -> None:
        s = self.session
        self._report_pub = s.declare_publisher(keys.adversary_key(self.config.name))
        self._declared = [self._report_pub,
                          subscribe(s, keys.sim_channel(keys.TRUTH), self._on_truth),
                          subscribe(s, keys.plan_key("*"), self._on_plan)]

    def close_c2(self) -> None:
        if self.active and self.session is not None:
            self.finish(self.clock.now_s())
            time.sleep(0.1)  # let the last samples leave before the session closes
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []

    def banner(self) -> str:
        c = self.config
        end = "until stopped" if c.end_t_s is None else f"to t = {c.end_t_s:g} s"
        return (f"{self.PROG}: {self.ACTION.value} from update {c.start_update} "
                f"(t = {c.start_t_s:g} s) {end}; speedup {c.speedup}")

    def ready(self) -> bool:
        """Ready for the drill once the TRUE position of every vehicle was heard."""
        with self._lock:
            return all(v in self.truth for v in self.config.mission.vehicle_ids)

    def sync_clock(self) -> bool:
        """Without ``--t0-wall``, adopt the simulators' mission time from the first Truth
        heard (once); True when the clock is the simulators'. Started by a drill
        (``--t0-from-drill``): True once the drill's clock is adopted."""
        if self.config.t0_from_drill:
            return not self.clock_pending
        if self.config.t0_wall is not None or self._synced:
            return True
        with self._lock:
            if not self.truth:
                return False
            skew, self.skew_s = self.skew_s, 0.0
        self.clock.t0_wall -= skew / self.config.speedup
        self._synced = True
        log.info("%s: adopted the simulators' mission clock (t = %.2f s)", self.PROG,
                 self.clock.now_s())
        return False

    def on_tick(self, t_s: float, wall_s: float) -> None:
        c = self.config
        if not self.sync_clock():
            return
        # (on a drill's clock: from mission time 0 on, when every simulator has adopted it)
        if (abs(self.skew_s) > LEASE_S / 2 and not self._skew_said
                and (t_s >= 0.0 or not c.t0_from_drill)):
            log.warning("%s: the simulators' mission clock is %+.1f s off ours: pass the "
                        "drill's --t0-wall (signals would lapse early or late)", self.PROG,
                        self.skew_s)
            self._skew_said = True
        if self.since_t_s is None:
            if t_s < c.start_t_s:
                return
            named = self.named_targets()
            with self._lock:
                positions = true_positions(c.mission, self.truth)
                ready = positions is not None or (
                    named is not None and all(v in self.truth for v in named))
            if not ready:
                if not self._waiting_said:
                    log.info("%s: waiting for the TRUE positions on the bus", self.PROG)
                    self._waiting_said = True
                return
            try:
                self.targets = named or self.choose(positions)
                self.capture(t_s)
            except TargetError as exc:
                log.warning("%s: t = %.2f s: nothing to attack: %s", self.PROG, t_s, exc)
                self.stop.set()
                return
            self.since_t_s = t_s
            print(f"{self.PROG}: t = {t_s:.2f} s: {self.ACTION.value} "
                  f"{'-'.join(self.targets)} ({self.strategy()})", flush=True)
        if not self.active:
            return
        if c.end_t_s is not None and t_s >= c.end_t_s:
            self.finish(t_s)
            self.stop.set()
            return
        with self._lock:
            new_plan, self._new_plan = self._new_plan, False
        if t_s >= self._next_signal_t or new_plan:  # a victim told to move: follow at once
            self._next_signal_t = max(self._next_signal_t + SIGNAL_PERIOD_S, t_s)
            self.attack(t_s, t_s + LEASE_S)
            self.signals += 1
        if t_s >= self._next_report_t:
            self._next_report_t = max(self._next_report_t + REPORT_PERIOD_S, t_s)
            self.report(t_s)

    def finish(self, t_s: float) -> None:
        """End the attack at ``t_s``: release the signal, say so once."""
        self.release(t_s)
        self.until_t_s = t_s
        self.report(t_s)
        print(f"{self.PROG}: t = {t_s:.2f} s: stopped {self.ACTION.value} "
              f"{'-'.join(self.targets)}", flush=True)

    def report(self, t_s: float) -> None:
        until = self.until_t_s if self.until_t_s is not None else self.config.end_t_s
        msg = AdversaryReport(self.config.name, self.ACTION.value, self.targets, self.active,
                              float(t_s), self.since_t_s, until, self.strategy(),
                              self.claimed())
        self._report_pub.put(encode(msg))
        self.reports += 1

    def summary_facts(self) -> list[str]:
        dropped = f"dropped {self.dropped} malformed samples"
        if self.since_t_s is None:
            return ["never attacked", dropped]
        end = "" if self.until_t_s is None else f" to t = {self.until_t_s:.2f} s"
        return [f"{self.ACTION.value} {'-'.join(self.targets)} from t = {self.since_t_s:.2f} s"
                f"{end}", f"{self.signals} signals, {self.reports} reports", dropped]

    # --- subclass hooks ----------------------------------------------------------------------

    def named_targets(self) -> tuple[str, ...] | None:
        """The targets named by the flags (None: ``worst``, chosen by :meth:`choose`)."""
        raise NotImplementedError

    def choose(self, positions_enu_m: np.ndarray) -> tuple[str, ...]:
        """The worst-case targets at these (n, 3) TRUE positions (mission order)."""
        raise NotImplementedError

    def capture(self, t_s: float) -> None:
        """Called once when the attack starts at ``t_s`` (``self.targets`` is set)."""

    def attack(self, t_s: float, until_t_s: float) -> None:
        raise NotImplementedError

    def release(self, t_s: float) -> None:
        raise NotImplementedError

    def strategy(self) -> str:
        return ""

    def claimed(self) -> dict[str, Vec3]:
        return {}
