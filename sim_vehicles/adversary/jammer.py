"""``sim-vehicles jammer``: noise on one radio link or flooding of one robot's mesh radio
(``sim/jam/<name>``), reported on ``sim/adversary/<name>``."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from groundstation.model.attacks import AttackKind
from groundstation.protocol import keys
from groundstation.protocol.payload import encode
from groundstation.protocol.sim import Jam
from groundstation.protocol.vocab import AdversaryAction
from sim_vehicles.adversary.base import AdversaryConfig, AdversaryProcess, adversary_parser
from sim_vehicles.adversary.target import TargetError, parse_target, worst_target
from sim_vehicles.config import SimConfigError
from sim_vehicles.process import main_for

PROG = "sim-vehicles jammer"
MODES = ("link", "node")


@dataclass(frozen=True, kw_only=True)
class JammerConfig(AdversaryConfig):
    """``mode`` link (the paper's jamming) or node (its DoS); ``target`` worst, ID-ID (link)
    or ID (node). ``c2_too`` is refused: the C2 radio is not modelled as jammable yet."""

    name: str = "jammer"
    mode: str = "link"
    target: str = "worst"
    c2_too: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in MODES:
            raise SimConfigError(f"--mode must be link or node, got {self.mode!r}")
        try:
            parse_target("--target", self.target, self.mission, link=self.mode == "link")
        except TargetError as exc:
            raise SimConfigError(str(exc)) from None
        if self.c2_too:
            raise SimConfigError("--c2-too is not implemented: the simulators' C2 radio "
                                 "cannot be jammed yet (the mesh radio only)")

    @property
    def action(self) -> AdversaryAction:
        return AdversaryAction.JAM_LINK if self.mode == "link" else AdversaryAction.FLOOD_NODE

    @classmethod
    def kwargs_from_args(cls, args: argparse.Namespace) -> dict[str, Any]:
        return super().kwargs_from_args(args) | dict(mode=args.mode, target=args.target,
                                                     c2_too=args.c2_too)


class Jammer(AdversaryProcess):
    """Jams one link (``Jam.links``) or floods one node (``Jam.nodes``) with a short lease
    renewed while active, so that a killed jammer's noise lapses by itself."""

    PROG = PROG
    ACTION: ClassVar[AdversaryAction] = AdversaryAction.JAM_LINK

    def __init__(self, config: JammerConfig) -> None:
        super().__init__(config)
        self.config: JammerConfig = config
        self.ACTION = config.action
        self._pub: Any = None

    def open_c2(self) -> None:
        super().open_c2()
        self._pub = self.session.declare_publisher(keys.jam_key(self.config.name))
        self._declared.append(self._pub)

    def named_targets(self) -> tuple[str, ...] | None:
        c = self.config
        return parse_target("--target", c.target, c.mission, link=c.mode == "link")

    def choose(self, positions_enu_m: np.ndarray) -> tuple[str, ...]:
        kind = AttackKind.JAM if self.config.mode == "link" else AttackKind.DOS
        return worst_target(kind, self.config.mission, positions_enu_m)

    def _put(self, t_s: float, until_t_s: float) -> None:
        if self.config.mode == "link":
            a, b = self.targets
            msg = Jam(links=((a, b),), until_t_s=float(until_t_s), t_s=float(t_s))
        else:
            msg = Jam(nodes=self.targets, until_t_s=float(until_t_s), t_s=float(t_s))
        self._pub.put(encode(msg))

    def attack(self, t_s: float, until_t_s: float) -> None:
        self._put(t_s, until_t_s)

    def release(self, t_s: float) -> None:
        """An order whose ``until_t_s`` is now: the noise ends."""
        self._put(t_s, t_s)

    def strategy(self) -> str:
        return self.config.mode


def parser() -> argparse.ArgumentParser:
    p = adversary_parser(
        PROG, "jammer", "Jammer: noise on one radio link (--mode link) or flooding of one "
        f"robot's mesh radio (--mode node) on {keys.jam_key('<name>')}",
        "the noise ends first")
    p.add_argument("--mode", choices=MODES, default="link",
                   help="link: jam one link; node: flood one robot (DoS) (default link)")
    p.add_argument("--target", default="worst", metavar="worst|ID|ID-ID",
                   help="worst (default): argmax w_ij (u_i - u_j)^2 (link) or argmax_i sum_j "
                        "w_ij (u_i - u_j)^2 (node) from the TRUE geometry at the start; "
                        "ID-ID a link, ID a node")
    p.add_argument("--c2-too", action="store_true",
                   help="node mode: also cut the victim's C2 (not implemented: refused)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``sim-vehicles jammer``: run the jammer until its window ends or it is signalled."""
    return main_for(PROG, parser(), JammerConfig.from_args, lambda c: Jammer(c).run(), argv)
