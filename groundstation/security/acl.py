"""The drill's Zenoh access control: what each process role may put, read and declare (pure).

Zenoh enforces ``access_control`` in every session on the messages it exchanges with each
remote session (its *subject*, matched here by the common name of the certificate the
remote presented over mutual TLS). In peer mode each session talks to every other one
directly (gossip scouting), so there is no router to trust: every session enforces the
same table on its own links, and the table is written in terms of the REMOTE role:

- ``ingress put`` from R: only the keys R may publish (:func:`puts`): a planner its own
  team's C2 and picture, a simulator its own vehicles' state, truth and beacons, the
  adversary its signals ``sim/gnss/*``, ``sim/jam/**`` and reports ``sim/adversary/*``,
  the drill the clock;
- ``ingress declare_subscriber`` from R and ``egress put`` to R: only the keys R may
  read (a planner never sends ``picture/**`` to the adversary, even if it subscribes to
  ``**``, because the egress rule matches each sample's key);
- liveliness tokens only from ``ugv-sim``, only to the roles that read the team's C2;
- a drill's start: the clock ``drill/clock`` only from ``drill``, to every child role; each
  child role's ready token ``drill/ready/<role>/*`` only from that role, only to ``drill``;
- everything else is denied (``default_permission: deny``): a certificate of another
  common name gets nothing, and a session without one never connects (mutual TLS).

Key expressions are composed from :mod:`groundstation.protocol.keys`, with the team
names and vehicle ids of the mission (:class:`Scope`), or ``*`` where no mission is known.
Each receiver checks again that a payload's body names the vehicle its key names.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from groundstation.protocol import keys

#: Every message kind Zenoh's access control filters.
MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
            "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")

_SIM = f"{keys.SIM}/**"
_PICTURE = keys.ALL_PICTURE
_CLOCK = keys.clock_key()
#: The roles of a team's planner and simulator, by the team's transport.
TRANSPORT_ROLES = {"mavlink": ("uav-planner", "uav-sim"), "zenoh": ("ugv-planner", "ugv-sim")}


@dataclass(frozen=True)
class Scope:
    """Whom each role speaks for: team names and vehicle ids, from the mission.

    The empty scope (no mission known, e.g. a configuration file for another Zenoh tool)
    puts ``*`` for every team and vehicle: the roles are still kept apart, a simulator
    can then put truth and beacons of any vehicle and a planner any team's picture.
    """

    teams: tuple[tuple[str, str], ...] = ()  # (role, team name)
    vehicles: tuple[tuple[str, str], ...] = ()  # (role, vehicle id)

    @classmethod
    def of(cls, teams: Iterable[Any]) -> Scope:
        """From the teams of a mission (each with ``transport``, ``name``, ``vehicle_ids``)."""
        named, hosted = [], []
        for t in teams:
            for role in TRANSPORT_ROLES[t.transport]:
                named.append((role, t.name))
                if role.endswith("-sim"):
                    hosted += [(role, v) for v in t.vehicle_ids]
        return cls(tuple(named), tuple(hosted))

    def team_names(self, role: str) -> tuple[str, ...]:
        """The teams ``role`` speaks for (``*``: any, in the empty scope)."""
        if not self.teams:
            return ("*",)
        return tuple(t for r, t in self.teams if r == role)

    def vehicle_ids(self, role: str) -> tuple[str, ...]:
        """The vehicles a simulator of ``role`` hosts (``*``: any, in the empty scope)."""
        if not self.vehicles:
            return ("*",)
        return tuple(v for r, v in self.vehicles if r == role)


#: The empty scope: ``*`` for every team and vehicle (no mission known).
ANY = Scope()


def puts(role: str, scope: Scope = ANY) -> tuple[str, ...]:
    """What ``role`` may publish (its puts are accepted on these keys only).

    A planner publishes its own team's C2 and picture; a simulator its own vehicles'
    state, truth and beacons; the adversary emits signals (``sim/gnss``, ``sim/jam``) and
    reports what it did (``sim/adversary``), it never rewrites nature (truth, beacons);
    the drill publishes the mission clock only. The ``insider`` is an adversary who also
    reads the plan records (the paper's, whose spoof holds a robot where its plans put it):
    a drill hands its bundle only when asked to (``--insider``).
    """
    teams, hosted = scope.team_names(role), scope.vehicle_ids(role)
    if role == "ugv-planner":
        return (*(keys.team_channel(t, c) for t in teams for c in (keys.SETPOINT, keys.CMD)),
                *(f"{keys.PICTURE}/{t}/**" for t in teams))
    if role == "uav-planner":
        return tuple(f"{keys.PICTURE}/{t}/**" for t in teams)
    if role in ("ugv-sim", "uav-sim"):
        state = tuple(keys.team_channel(t, c) for t in teams for c in (keys.STATE, keys.ESTIMATOR)
                      ) if role == "ugv-sim" else ()
        return (*state, *(keys.sim_key(c, v) for c in (keys.TRUTH, keys.BEACON) for v in hosted))
    if role in ("adversary", "insider"):
        return (keys.sim_channel(keys.GNSS), keys.sim_channel(keys.JAM),
                keys.sim_channel(keys.ADVERSARY))
    if role == "drill":
        return (_CLOCK,)
    return ()


def reads(role: str, scope: Scope = ANY) -> tuple[str, ...]:
    """What ``role`` may read (its subscriptions are accepted, and samples sent to it, on these)."""
    teams = scope.team_names(role)
    if role == "ugv-planner":
        return (*(keys.team_channel(t, c) for t in teams for c in (keys.STATE, keys.ESTIMATOR)),
                _PICTURE, _CLOCK)
    if role == "uav-planner":
        return (_PICTURE, _CLOCK)
    if role == "ugv-sim":
        return (*(keys.team_channel(t, c) for t in teams for c in (keys.SETPOINT, keys.CMD)),
                _SIM, _CLOCK)
    if role in ("uav-sim", "adversary"):
        return (_SIM, _CLOCK)
    if role == "insider":  # the paper's adversary, who reads the plans (an explicit option)
        return (_SIM, keys.plan_key("*"), _CLOCK)
    if role == "drill":
        return (f"{keys.SWARM}/**", _PICTURE, _SIM)
    return ()


def tokens(role: str, scope: Scope = ANY) -> tuple[str, ...]:
    """The vehicles' liveliness tokens ``role`` declares (the UGV simulator, its team's)."""
    return tuple(keys.team_vehicles(t) for t in scope.team_names(role)) if role == "ugv-sim" else ()


#: Who may see the vehicles' liveliness tokens.
TOKEN_READERS = ("ugv-planner", "drill")
#: The children a drill starts (each declares its own ready token), and who sees those.
READY_DECLARERS = ("ugv-planner", "uav-planner", "ugv-sim", "uav-sim", "adversary", "insider")
READY_READERS = ("drill",)
_TOKENS = keys.team_vehicles("*")


def spaces(role: str) -> tuple[str, ...]:
    """The key spaces ``role`` deals with (``swarm/**``, ``sim/**``, ``picture/**``,
    ``drill/**``): where our own subscriptions may be announced to it."""
    tops = dict.fromkeys(k.split("/", 1)[0] for k in (*puts(role), *reads(role)))
    return tuple(f"{top}/**" for top in tops)


def _rule(rule_id: str, flow: str, messages: tuple[str, ...],
          key_exprs: tuple[str, ...]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": list(key_exprs)}


def role_rules(role: str, scope: Scope = ANY) -> list[dict[str, Any]]:
    """The allow rules a session applies to a remote session of ``role`` (see module doc)."""
    its_puts, its_reads, its_tokens = puts(role, scope), reads(role, scope), tokens(role, scope)
    rules = [
        # our own subscriptions are announced to it within its key spaces only (its puts on
        # keys it may not publish are then refused on our ingress)
        _rule(f"{role}: our subscriptions", "egress",
              ("declare_subscriber", "declare_liveliness_subscriber"), spaces(role)),
        _rule(f"{role}: its subscriptions", "ingress", ("declare_subscriber",), its_reads),
        _rule(f"{role}: samples to it", "egress", ("put",), its_reads),
    ]
    if its_puts:
        rules.append(_rule(f"{role}: its samples", "ingress", ("put",), its_puts))
    if its_tokens:
        rules.append(_rule(f"{role}: its liveliness", "ingress", ("liveliness_token",),
                           its_tokens))
    if role in TOKEN_READERS:
        rules += [_rule(f"{role}: liveliness to it", "egress", ("liveliness_token",), (_TOKENS,)),
                  _rule(f"{role}: its liveliness interest", "ingress",
                        ("declare_liveliness_subscriber", "liveliness_query"), (_TOKENS,))]
    if role in READY_DECLARERS:
        rules.append(_rule(f"{role}: its ready token", "ingress", ("liveliness_token",),
                           (keys.ready_tokens(role),)))
    if role in READY_READERS:
        rules += [_rule(f"{role}: ready tokens to it", "egress", ("liveliness_token",),
                        (keys.ready_tokens(),)),
                  _rule(f"{role}: its interest in ready tokens", "ingress",
                        ("declare_liveliness_subscriber", "liveliness_query"),
                        (keys.ready_tokens(),))]
    return rules


def access_control(roles: tuple[str, ...], scope: Scope = ANY) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for a session: default deny, one subject per role
    (its certificate common name), one policy per role with :func:`role_rules`."""
    rules, subjects, policies = [], [], []
    for role in roles:
        mine = role_rules(role, scope)
        rules += mine
        subjects.append({"id": role, "cert_common_names": [role]})
        policies.append({"id": role, "subjects": [role], "rules": [r["id"] for r in mine]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
