"""A drill's adversary: the processes that play the mission's attacks, and what they did."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from groundstation.attack_kinds import TEAM_SPOOF, by_action, by_alert, play_of
from groundstation.drill.supervise import Child
from groundstation.mission import Mission
from groundstation.model.attacks import AttackKind, TargetShape, attack_model
from groundstation.model.faults import Faults, union
from groundstation.model.game import AttackResolution, play
from groundstation.model.schedule import WORST, AttackSpec
from groundstation.model.spec import GameSpec
from groundstation.protocol.payload import PayloadError, decode
from groundstation.protocol.sim import AdversaryReport


def target_arg(attack: AttackSpec, vehicle_ids: Sequence[str]) -> str:
    """The adversary's ``--victim`` / ``--target`` value: ``worst``, ``uav3`` or ``uav1-ugv4``."""
    t = attack.target
    if t == WORST:
        return WORST
    if isinstance(t, tuple):
        return f"{vehicle_ids[t[0]]}-{vehicle_ids[t[1]]}"
    return vehicle_ids[t]


def adversary_argv(attack: AttackSpec, mission: Mission, exe: Callable[[str], str],
                   common: Sequence[str], name: str | None = None,
                   spoof_strategy: str = "hold") -> list[str]:
    """The command line of the process that plays ``attack`` (it keeps the attack's window
    on the shared mission clock itself: started with the drill, it waits); ``name`` is its
    source name on the bus (``sim/adversary/<name>``), distinct per attack; a spoofer plays
    ``spoof_strategy`` (hold or drag; ``team-hold``, ``team-drag``: on every vehicle of the
    target's team, ``--victim team:NAME``, or of the worst victim's, ``team:worst``)."""
    row = play_of(attack.kind)
    target = target_arg(attack, mission.vehicle_ids)
    team = row.strategy_flag is not None and spoof_strategy.startswith(TEAM_SPOOF)
    if team:
        spoof_strategy = spoof_strategy[len(TEAM_SPOOF):]
        named = target != WORST and mission.team_of[mission.vehicle_ids.index(target)]
        target = f"team:{named or WORST}"
    argv = [exe("sim-vehicles"), row.adversary, str(mission.source),
            *(("--name", name) if name else ()), *row.adversary_flags, row.target_flag,
            target, "--start-update", str(attack.start_update)]
    if attack.duration_updates is not None:
        argv += ["--duration-updates", str(attack.duration_updates)]
    if row.strategy_flag is not None:
        argv += [row.strategy_flag, spoof_strategy]
    return argv + list(common)


def adversary_children(mission: Mission, exe: Callable[[str], str], common: Sequence[str],
                       logs: Path, spoof_strategy: str = "hold") -> list[Child]:
    """One child per attack of ``mission``, named ``<kind>-<spoofer|jammer><i>`` (never
    restarted: a crashed adversary is a failure of the drill, not a planner's hiccup)."""
    children = []
    for i, attack in enumerate(mission.attacks, start=1):
        name = f"{attack.kind}-{play_of(attack.kind).adversary}{i}"
        argv = adversary_argv(attack, mission, exe, common, name, spoof_strategy)
        children.append(Child(name, argv, logs / f"{name}.log", finishes=True))
    return children


InForce = tuple[AttackKind, int | tuple[int, int]]


class AdversaryLog:
    """What the adversary processes say they did (``sim/adversary/**``), for the scorer.

    Each report gives the attack's interval on the mission clock (``since_t_s``, and
    ``until_t_s`` once it ended or when it is planned to end); an active attack whose
    reports stop for ``stale_s`` wall seconds (a killed adversary, whose noise lapses)
    ended when it was last heard. Thread-safe.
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

    def in_force(self, t_s: float) -> list[InForce]:
        """(kind, target index or index pair) of every attack in force at mission time ``t_s``
        (the drill asks at the middle of each update slot, where no boundary is near); an
        adversary attacking several vehicles at once (a team's spoof) attacks each."""
        now = self.wall()
        with self.lock:
            latest = list(self.latest.values())
        out: list[InForce] = []
        for r, seen in latest:
            until = r.until_t_s
            if r.active and now - seen > self.stale_s:
                until = r.t_s if until is None else min(until, r.t_s)
            if r.since_t_s is None or t_s < r.since_t_s or (until is not None and t_s >= until):
                continue
            idx = [self.index[v] for v in r.targets if v in self.index]
            row = by_action(r.action)
            if row is None or len(idx) != len(r.targets):
                continue
            if row.target is TargetShape.LINK and len(idx) == 2:
                out.append((row.kind, (idx[0], idx[1])))
            elif row.target is TargetShape.VEHICLE and idx:
                out += [(row.kind, i) for i in idx]
        return sorted(out, key=str)

    def reported(self) -> set[InForce]:
        """Every (kind, target) an adversary reported at some time (a link's pair sorted)."""
        with self.lock:
            latest = [r for r, _ in self.latest.values()]
        out: set[InForce] = set()
        for r in latest:
            idx = [self.index[v] for v in r.targets if v in self.index]
            row = by_action(r.action)
            if row is not None and len(idx) == row.target.size:
                out.add((row.kind, tuple(sorted(idx)) if row.target is TargetShape.LINK else idx[0]))
        return out

    @staticmethod
    def faults(in_force: Sequence[InForce]) -> Faults:
        """What the attacks in force do to the network, as simulate counts them."""
        return union(attack_model(kind).effect(target) for kind, target in in_force)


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


#: Updates after an attack's end during which an alert about it still counts as right.
ALERT_GRACE_UPDATES = 2


def _names(target: int | tuple[int, int], ids: Sequence[str]) -> tuple[str, ...]:
    return (ids[target[0]], ids[target[1]]) if isinstance(target, tuple) else (ids[target],)


def _matches(alert: Any, kind: AttackKind, names: tuple[str, ...]) -> bool:
    return by_alert(alert.kind) is play_of(kind) and set(alert.targets) == set(names)


def score_attacks(doc: dict, played: Sequence[AttackResolution], alerts: Sequence[Any],
                  predicted: dict[AttackResolution, dict] | None = None,
                  reference_final: float | None = None) -> dict:
    """The drill's ``attacks``, ``alerts`` and ``false_alarms`` (docs/contracts.md).

    ``doc`` is the drill's results document (TRUE ``lambda2`` and ``attacks`` per update),
    ``played`` the attacks in force at some update, ``alerts`` the planners' alerts (picture
    ``Alert`` payloads), ``predicted`` simulate's ``{"drop", "final", "lambda2"}`` for the same attack,
    ``reference_final`` the attack-free equilibrium the final lambda_2 is compared with.
    """
    ids, updates = doc["vehicles"], doc["updates"]
    raised = [a for a in alerts if a.active]
    windows, rows = [], []
    for a in played:
        names = _names(a.target, ids)
        entry = {"kind": a.kind.value, "target": list(names) if len(names) == 2 else names[0]}
        ks = [u["k"] for u in updates if entry in u["attacks"]]
        start, last = ks[0], ks[-1]
        end = None if last == updates[-1]["k"] else last
        windows.append((a.kind, names, start, last))
        drop = _drop_and_final([u["lambda2"] for u in updates], doc["initial_lambda2"], start,
                               last)["drop"]
        hit = next((x for x in raised if _matches(x, a.kind, names) and x.k >= start), None)
        final = doc["final_lambda2"]
        rows.append({
            **entry, "start_update": start, "end_update": end,
            "detected_update": None if hit is None else hit.k,
            "detected_as": None if hit is None else str(hit.kind),
            "lambda2_truth_drop": drop,
            "final_fraction": None if not reference_final else final / reference_final,
            "predicted": (predicted or {}).get(a)})
    false = [x for x in raised if not any(
        _matches(x, kind, names) and start <= x.k <= last + ALERT_GRACE_UPDATES
        for kind, names, start, last in windows)]
    return {"attacks": rows, "false_alarms": len(false),
            "alerts": [{"t_s": x.t_s, "update": x.k, "team": x.team, "kind": str(x.kind),
                        "target": list(x.targets), "active": x.active, "evidence": dict(x.evidence),
                        "text": x.text, "false_alarm": any(x is f for f in false)}
                       for x in alerts]}


def blamed_lines(score: dict) -> list[str]:
    """One line per false alarm of :func:`score_attacks`: who was blamed for what, by whom."""
    return [f"the {a['team']} planner blamed {', '.join(a['target'])} ({a['kind']}, update "
            f"{a['update']}) with no such attack on {'it' if len(a['target']) == 1 else 'them'}"
            for a in score["alerts"] if a.get("false_alarm")]


def _drop_and_final(lam: Sequence[float], lam0: float, start: int, last: int) -> dict:
    before = lam0 if start == 1 else lam[start - 2]
    return {"drop": before - min(lam[start - 1:last]), "final": lam[-1]}


def predict(spec: GameSpec, doc: dict, played: Sequence[AttackResolution]
            ) -> tuple[dict[AttackResolution, dict], float]:
    """simulate's prediction of each attack the drill played (same kind, same target, same
    window, on the mission's start: ``drop``, ``final`` and ``lambda2``, its lambda_2 at
    updates 0..n) and simulate's attack-free final lambda_2."""
    n = len(doc["updates"])
    calm = play(spec.with_attacks(()), updates=n, with_team_optimal=False)
    out = {}
    for a in played:
        ids = doc["vehicles"]
        names = _names(a.target, ids)
        entry = {"kind": a.kind.value, "target": list(names) if len(names) == 2 else names[0]}
        ks = [u["k"] for u in doc["updates"] if entry in u["attacks"]]
        duration = None if ks[-1] == doc["updates"][-1]["k"] else ks[-1] - ks[0] + 1
        game = play(spec.with_attacks((AttackSpec(a.kind, ks[0], duration, a.target),)), updates=n,
                    with_team_optimal=False)
        out[a] = {**_drop_and_final(list(game.lambda2), game.initial_lambda2, ks[0], ks[-1]),
                  "lambda2": [float(game.initial_lambda2)] + [float(x) for x in game.lambda2]}
    return out, float(calm.lambda2[-1])
