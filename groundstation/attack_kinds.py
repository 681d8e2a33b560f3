"""Each attack kind above the model, one row: the adversary process that plays it in a drill,
what it reports on the physics bus, the alert a planner raises for it, how the live scene marks
its target and the colour of its runs in figures. The model's row (target shape, worst-case
candidates, effect on the network) is :data:`groundstation.model.attacks.ATTACKS`."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from groundstation.model.attacks import AttackKind, TargetShape, attack_model
from groundstation.model.faults import Faults, union
from groundstation.protocol.vocab import AdversaryAction, AlertKind


@dataclass(frozen=True)
class AttackPlay:
    """How one attack kind is played and seen.

    ``adversary`` is the ``sim-vehicles`` subcommand that plays it and ``adversary_flags``
    the flags that choose this kind; ``target_flag`` names its target (``worst``, a vehicle
    or ``a-b``); ``strategy_flag``, if any, takes the drill's ``--spoof-strategy``.
    ``action`` is what the adversary reports doing on ``sim/adversary/<name>``, ``alert``
    what a planner raises when it detects it, ``mark`` the scene's label on an attacked
    vehicle (a link target is drawn as a jammed link instead) and ``colour`` the
    matplotlib colour of its runs.
    """

    kind: AttackKind
    adversary: str
    adversary_flags: tuple[str, ...]
    target_flag: str
    action: AdversaryAction
    alert: AlertKind
    mark: str
    colour: str
    strategy_flag: str | None = None

    @property
    def target(self) -> TargetShape:
        """What the kind aims at (the model's row)."""
        return attack_model(self.kind).target


#: Every attack kind, one row each (the same keys as the model's ``ATTACKS``).
PLAYS: dict[AttackKind, AttackPlay] = {p.kind: p for p in (
    AttackPlay(AttackKind.GPS, "spoofer", (), "--victim", AdversaryAction.SPOOF,
               AlertKind.SPOOFING, "SPOOFED", "tab:green", strategy_flag="--strategy"),
    AttackPlay(AttackKind.JAM, "jammer", ("--mode", "link"), "--target", AdversaryAction.JAM_LINK,
               AlertKind.JAMMING, "JAMMED", "tab:blue"),
    AttackPlay(AttackKind.DOS, "jammer", ("--mode", "node"), "--target",
               AdversaryAction.FLOOD_NODE, AlertKind.FLOODING, "FLOODED", "tab:red"),
)}

#: What a GPS spoofer's counterfeit claims (``sim-vehicles spoofer --strategy``).
SPOOF_STRATEGIES: tuple[str, ...] = ("hold", "drag")
#: A drill's ``--spoof-strategy`` ``team-<strategy>``: the strategy played on every vehicle of
#: the victim's team with one common counterfeit (``sim-vehicles spoofer --victim team:NAME``).
TEAM_SPOOF = "team-"
DRILL_SPOOF_STRATEGIES: tuple[str, ...] = (*SPOOF_STRATEGIES,
                                           *(TEAM_SPOOF + s for s in SPOOF_STRATEGIES))

#: The attack kinds, in table order (the study's and the CLI's choices).
KINDS: tuple[str, ...] = tuple(str(k) for k in PLAYS)

_BY_ACTION = {p.action: p for p in PLAYS.values()}
_BY_ALERT = {p.alert: p for p in PLAYS.values()}


def play_of(kind: AttackKind | str) -> AttackPlay:
    """The row of attack ``kind`` (ValueError naming the known kinds for another)."""
    return PLAYS[attack_model(kind).kind]


def by_action(action: AdversaryAction | str) -> AttackPlay | None:
    """The row whose adversary reports ``action`` (None for an action no kind plays)."""
    try:
        return _BY_ACTION.get(AdversaryAction(action))
    except ValueError:
        return None


def by_alert(alert: AlertKind | str) -> AttackPlay | None:
    """The row whose detection raises ``alert`` (None for an alert no kind answers)."""
    try:
        return _BY_ALERT.get(AlertKind(alert))
    except ValueError:
        return None


def effect_of(kind: AttackKind | str, targets: Iterable[int]) -> Faults:
    """What an attack of ``kind`` on vehicle indices ``targets`` (one, or a link's two) does
    to the network, or no damage when ``targets`` does not fit the kind's target shape."""
    model = attack_model(kind)
    idx = tuple(int(i) for i in targets)
    if len(idx) != model.target.size or len(set(idx)) != len(idx):
        return Faults()
    return model.effect(idx if model.target is TargetShape.LINK else idx[0])


def effects(attacks: Iterable[tuple[AttackKind | str, Iterable[int]]]) -> Faults:
    """All ``(kind, target indices)`` at once."""
    return union(effect_of(kind, targets) for kind, targets in attacks)
