"""A drill's adversary: the spoofer and jammer processes that play the mission's attacks."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from groundstation.mission import Mission
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.model.vocab import AttackKind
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
