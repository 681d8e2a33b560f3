"""``sim-vehicles spoofer``: captures one vehicle's GNSS receiver (or every receiver of a team)
with a counterfeit stronger than the sky (``sim/gnss/<victim>``) and reports what it did on
``sim/adversary/<name>``."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from groundstation.attack_kinds import SPOOF_STRATEGIES
from groundstation.model.attacks import AttackKind
from groundstation.protocol import keys
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import GnssSpoof
from groundstation.protocol.vocab import AdversaryAction, Vec3
from sim_vehicles.adversary.base import AdversaryConfig, AdversaryProcess, adversary_parser
from sim_vehicles.adversary.target import (
    TEAM_PREFIX,
    WORST,
    TargetError,
    parse_victims,
    worst_target,
)
from sim_vehicles.config import SimConfigError, check_finite
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.process import main_for
from sim_vehicles.vehicle import vec3

PROG = "sim-vehicles spoofer"
STRATEGIES = SPOOF_STRATEGIES
SKY_DBM = GnssReceiver.sky_power_dbm


@dataclass(frozen=True, kw_only=True)
class SpooferConfig(AdversaryConfig):
    """``victim``: "worst", an id or ``team:NAME`` (every vehicle of team NAME, ``team:worst``
    the worst victim's team); ``strategy`` hold|drag; ``drag_m_s`` the drag speed; ``power_dbm``
    the counterfeit's power at the antenna (must beat the sky's -130 dBm)."""

    name: str = "spoofer"
    victim: str = "worst"
    strategy: str = "hold"
    drag_m_s: float = 0.5
    power_dbm: float = -100.0

    def __post_init__(self) -> None:
        super().__post_init__()
        try:
            parse_victims("--victim", self.victim, self.mission)
        except TargetError as exc:
            raise SimConfigError(str(exc)) from None
        if self.strategy not in STRATEGIES:
            raise SimConfigError(f"--strategy must be hold or drag, got {self.strategy!r}")
        check_finite("--drag-m-s", self.drag_m_s)
        if not (math.isfinite(self.power_dbm) and self.power_dbm > SKY_DBM):
            raise SimConfigError(f"--power-dbm must be a finite power above the sky's "
                                 f"{SKY_DBM:g} dBm to capture a receiver, got {self.power_dbm}")

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        return super().kwargs_from_args(args) | dict(
            victim=args.victim, strategy=args.strategy, drag_m_s=args.drag_m_s,
            power_dbm=args.power_dbm)


def drag_heading(seed: int) -> np.ndarray:
    """(3,) horizontal unit vector the ``drag`` counterfeit walks along (seeded azimuth)."""
    azimuth = np.random.default_rng([seed, 7]).uniform(0.0, 2 * np.pi)
    return np.array([math.cos(azimuth), math.sin(azimuth), 0.0])


class Spoofer(AdversaryProcess):
    """GPS spoofing of one victim, or of every vehicle of a team (a counterfeit reaches every
    receiver in range): ``hold`` claims each victim's latest planned setpoint (before any
    plan: its TRUE position at capture); ``drag`` claims each victim's TRUE position plus one
    common offset growing at ``drag_m_s`` along :func:`drag_heading`."""

    PROG = PROG
    ACTION: ClassVar[AdversaryAction] = AdversaryAction.SPOOF

    def __init__(self, config: SpooferConfig) -> None:
        super().__init__(config)
        self.config: SpooferConfig = config
        self.capture_enu_m: dict[str, np.ndarray] = {}
        self.heading = drag_heading(config.seed)
        self._claim: dict[str, Vec3] = {}
        self._pub: dict[str, Any] = {}

    def named_targets(self) -> tuple[str, ...] | None:
        c = self.config
        return parse_victims("--victim", c.victim, c.mission)

    def choose(self, positions_enu_m: np.ndarray) -> tuple[str, ...]:
        (worst,) = worst_target(AttackKind.GPS, self.config.mission, positions_enu_m)
        if self.config.victim == TEAM_PREFIX + WORST:  # the worst victim's whole team
            m = self.config.mission
            return m.team(m.team_of[m.vehicle_ids.index(worst)]).vehicle_ids
        return (worst,)

    def capture(self, t_s: float) -> None:
        for victim in self.targets:
            self.capture_enu_m[victim] = self.true_position(victim)
            self._pub[victim] = self.session.declare_publisher(keys.gnss_key(victim))
            self._declared.append(self._pub[victim])

    def claim(self, t_s: float, victim: str) -> np.ndarray:
        """The position the counterfeit claims for ``victim`` at mission time ``t_s``."""
        assert victim in self.capture_enu_m and self.since_t_s is not None
        if self.config.strategy == "hold":
            planned = self.latest_setpoint(victim)
            return self.capture_enu_m[victim] if planned is None else np.array(planned, dtype=float)
        offset = self.heading * self.config.drag_m_s * (t_s - self.since_t_s)
        return self.true_position(victim) + offset

    def _put(self, t_s: float, until_t_s: float) -> None:
        for victim in self.targets:
            self._claim[victim] = vec3(self.claim(t_s, victim))
            msg = GnssSpoof(victim, self.config.name, float(self.config.power_dbm),
                            self._claim[victim], float(until_t_s), float(t_s))
            self._pub[victim].put(encode(msg))

    def attack(self, t_s: float, until_t_s: float) -> None:
        self._put(t_s, until_t_s)

    def release(self, t_s: float) -> None:
        """A signal whose ``until_t_s`` is now: the receivers return to the sky."""
        self._put(t_s, t_s)
        self._claim = {}

    def strategy(self) -> str:
        return self.config.strategy

    def claimed(self) -> dict[str, Vec3]:
        return dict(self._claim)


def parser() -> argparse.ArgumentParser:
    p = adversary_parser(
        PROG, "spoofer", "GPS spoofer: captures one vehicle's GNSS receiver, or every one of a "
        f"team, with a counterfeit on {keys.gnss_key('<victim>')} (following the unencrypted "
        "picture)",
        "it releases the receiver first")
    p.add_argument("--victim", default="worst", metavar="worst|ID|team:TEAM",
                   help="vehicle to spoof; worst: max weighted degree sum_j w_ij from the "
                        "TRUE geometry at the start (default); team:TEAM: every vehicle of "
                        "TEAM, with one common counterfeit offset (team:worst: the worst "
                        "victim's team)")
    p.add_argument("--strategy", choices=STRATEGIES, default="hold",
                   help="hold: claim the victim's latest planned setpoint (it stays put); "
                        "drag: claim the truth plus an offset growing at --drag-m-s")
    p.add_argument("--drag-m-s", type=float, default=0.5, metavar="V",
                   help="drag speed of the counterfeit, m/s (default %(default)s)")
    p.add_argument("--power-dbm", type=float, default=-100.0, metavar="P",
                   help="counterfeit power at the antenna, above the sky's -130 dBm "
                        "(default %(default)s)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``sim-vehicles spoofer``: run the spoofer until its window ends or it is signalled."""
    return main_for(PROG, parser(), SpooferConfig.from_args, lambda c: Spoofer(c).run(), argv)
