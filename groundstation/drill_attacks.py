"""A drill's adversary: the processes that play the mission's attacks, and what they did."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from groundstation.mission import Mission
from groundstation.model.game import AttackResolution
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.model.vocab import AttackKind
from groundstation.protocol.payload import PayloadError, decode
from groundstation.protocol.sim import AdversaryReport
from groundstation.protocol.vocab import AdversaryAction
from groundstation.supervise import Child

#: The ``sim-vehicles`` subcommand and the flags that play each attack kind.
ADVERSARY = {AttackKind.GPS: ("spoofer", ()), AttackKind.JAM: ("jammer", ("--mode", "link")),
             AttackKind.DOS: ("jammer", ("--mode", "node"))}


def target_arg(attack: AttackSpec, vehicle_ids: Sequence[str]) -> str:
    """The adversary's ``--victim`` / ``--target`` value: ``worst``, ``uav3`` or ``uav1-ugv4``."""
    t = attack.target
    if t == WORST:
        return WORST
    if isinstance(t, tuple):
        return f"{vehicle_ids[t[0]]}-{vehicle_ids[t[1]]}"
    return vehicle_ids[t]


def adversary_argv(attack: AttackSpec, mission: Mission, exe: Callable[[str], str],
                   common: Sequence[str]) -> list[str]:
    """The command line of the process that plays ``attack`` (it keeps the attack's window
    on the shared mission clock itself: started with the drill, it waits)."""
    sub, mode = ADVERSARY[attack.kind]
    flag = "--victim" if attack.kind is AttackKind.GPS else "--target"
    argv = [exe("sim-vehicles"), sub, str(mission.source), *mode,
            flag, target_arg(attack, mission.vehicle_ids), "--start-update", str(attack.start_update)]
    if attack.duration_updates is not None:
        argv += ["--duration-updates", str(attack.duration_updates)]
    return argv + list(common)


def adversary_children(mission: Mission, exe: Callable[[str], str], common: Sequence[str],
                       logs: Path) -> list[Child]:
    """One child per attack of ``mission``, named ``<kind>-<spoofer|jammer><i>`` (never
    restarted: a crashed adversary is a failure of the drill, not a planner's hiccup)."""
    children = []
    for i, attack in enumerate(mission.attacks, start=1):
        name = f"{attack.kind}-{ADVERSARY[attack.kind][0]}{i}"
        children.append(Child(name, adversary_argv(attack, mission, exe, common),
                              logs / f"{name}.log", finishes=True))
    return children


#: The paper's attack each adversary action plays.
KIND_OF = {AdversaryAction.SPOOF: AttackKind.GPS, AdversaryAction.JAM_LINK: AttackKind.JAM,
           AdversaryAction.FLOOD_NODE: AttackKind.DOS}
InForce = tuple[AttackKind, int | tuple[int, int]]


class AdversaryLog:
    """What the adversary processes say they did (``sim/adversary/**``), for the scorer.

    An attack is in force while its latest report says ``active`` and is at most
    ``stale_s`` wall seconds old (a killed adversary's noise lapses too). Thread-safe.
    """

    def __init__(self, vehicle_ids: Sequence[str], stale_s: float = 3.0,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.index = {v: i for i, v in enumerate(vehicle_ids)}
        self.stale_s, self.wall = stale_s, wall
        self.lock = threading.Lock()
        self.latest: dict[str, tuple[AdversaryReport, float]] = {}
        self.dropped = 0

    def on_sample(self, key: str, payload: bytes) -> None:
        try:
            report = decode(AdversaryReport, payload)
        except PayloadError:
            with self.lock:
                self.dropped += 1
            return
        with self.lock:
            self.latest[report.source] = (report, self.wall())

    def in_force(self) -> list[InForce]:
        """(kind, target index or index pair) of every attack in force now."""
        now = self.wall()
        with self.lock:
            reports = [r for r, seen in self.latest.values() if r.active and now - seen <= self.stale_s]
        out: list[InForce] = []
        for r in reports:
            idx = [self.index[v] for v in r.targets if v in self.index]
            kind = KIND_OF[AdversaryAction(r.action)]
            if kind is AttackKind.JAM and len(idx) == 2:
                out.append((kind, (idx[0], idx[1])))
            elif kind is not AttackKind.JAM and len(idx) == 1:
                out.append((kind, idx[0]))
        return sorted(out, key=str)

    @staticmethod
    def faults(in_force: Sequence[InForce]) -> tuple[list[tuple[int, int]], list[int]]:
        """Cut links and removed robots, as simulate counts jamming and DoS."""
        cut = [t for k, t in in_force if k is AttackKind.JAM and isinstance(t, tuple)]
        removed = [t for k, t in in_force if k is AttackKind.DOS and isinstance(t, int)]
        return cut, removed


def resolutions(specs: Sequence[AttackSpec], played: Sequence[Sequence[InForce]]
                ) -> tuple[list[tuple[AttackResolution, ...]], tuple[AttackResolution, ...]]:
    """Per update, the attacks in force as :class:`AttackResolution` s of the mission's
    specs (the first spec of that kind; an attack nobody asked for gets a spec of its own
    from the update it was first seen), and all of them in order of appearance."""
    seen: dict[InForce, AttackResolution] = {}
    per_update = []
    for k, in_force in enumerate(played, start=1):
        row = []
        for kind, target in in_force:
            key = (kind, target)
            if key not in seen:
                spec = next((s for s in specs if s.kind is kind), None) or AttackSpec(kind, k)
                seen[key] = AttackResolution(spec, target, "worst" if spec.target == WORST else "named")
            row.append(seen[key])
        per_update.append(tuple(row))
    return per_update, tuple(seen.values())
