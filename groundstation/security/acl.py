"""The drill's Zenoh access control: what each process role may put, read and declare (pure).

Zenoh enforces ``access_control`` in every session on the messages it exchanges with each
remote session (its *subject*, matched here by the common name of the certificate the
remote presented over mutual TLS). In peer mode each session talks to every other one
directly (gossip scouting), so there is no router to trust: every session enforces the
same table on its own links, and the table is written in terms of the REMOTE role:

- ``ingress put`` from R: only the keys R may publish (the UGV simulator takes setpoints
  from the ``ugv-planner`` subject only, every session takes ``picture/**`` from the
  planners and the drill only, ``sim/**`` from the simulators and the adversary);
- ``ingress declare_subscriber`` from R and ``egress put`` to R: only the keys R may
  read (a planner never sends ``picture/**`` to the adversary, even if it subscribes to
  ``**``, because the egress rule matches each sample's key);
- liveliness tokens only from ``ugv-sim``, only to the roles that read the team's C2;
- a drill's start: the clock ``drill/clock`` only from ``drill``, to every child role; each
  child role's ready token ``drill/ready/<role>/*`` only from that role, only to ``drill``;
- everything else is denied (``default_permission: deny``): a certificate of another
  common name gets nothing, and a session without one never connects (mutual TLS).

Key expressions are composed from :mod:`groundstation.protocol.keys` with ``*`` for the
team, so the rules hold for any name of the Zenoh team (``ugv`` in the case study).
"""

from __future__ import annotations

from typing import Any

from groundstation.protocol import keys

#: Every message kind Zenoh's access control filters.
MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
            "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")

_SETPOINT = keys.team_channel("*", keys.SETPOINT)
_CMD = keys.team_channel("*", keys.CMD)
_STATE = keys.team_channel("*", keys.STATE)
_TOKENS = keys.team_vehicles("*")
_SWARM = f"{keys.SWARM}/**"
_SIM = f"{keys.SIM}/**"
_PICTURE = keys.ALL_PICTURE
_CLOCK = keys.clock_key()

#: What each role may publish (its puts are accepted on these keys only).
PUTS: dict[str, tuple[str, ...]] = {
    "ugv-planner": (_SETPOINT, _CMD, _PICTURE),
    "uav-planner": (_PICTURE,),
    "ugv-sim": (_STATE, _SIM),
    "uav-sim": (_SIM,),
    "adversary": (_SIM,),
    "drill": (_PICTURE, _CLOCK),
}
#: What each role may read (its subscriptions are accepted, and samples sent to it, on these).
READS: dict[str, tuple[str, ...]] = {
    "ugv-planner": (_STATE, _PICTURE, _CLOCK),
    "uav-planner": (_PICTURE, _CLOCK),
    "ugv-sim": (_SETPOINT, _CMD, _SIM, _CLOCK),
    "uav-sim": (_SIM, _CLOCK),
    "adversary": (_SIM, _CLOCK),
    "drill": (_SWARM, _PICTURE, _SIM),
}
#: Who declares the vehicles' liveliness tokens, and who may see them.
TOKEN_DECLARERS = ("ugv-sim",)
TOKEN_READERS = ("ugv-planner", "drill")
#: The children a drill starts (each declares its own ready token), and who sees those.
READY_DECLARERS = ("ugv-planner", "uav-planner", "ugv-sim", "uav-sim", "adversary")
READY_READERS = ("drill",)


def spaces(role: str) -> tuple[str, ...]:
    """The key spaces ``role`` deals with (``swarm/**``, ``sim/**``, ``picture/**``,
    ``drill/**``): where our own subscriptions may be announced to it."""
    tops = dict.fromkeys(k.split("/", 1)[0] for k in (*PUTS[role], *READS[role]))
    return tuple(f"{top}/**" for top in tops)


def _rule(rule_id: str, flow: str, messages: tuple[str, ...],
          key_exprs: tuple[str, ...]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": list(key_exprs)}


def role_rules(role: str) -> list[dict[str, Any]]:
    """The allow rules a session applies to a remote session of ``role`` (see module doc)."""
    rules = [
        # our own subscriptions are announced to it within its key spaces only (its puts on
        # keys it may not publish are then refused on our ingress)
        _rule(f"{role}: our subscriptions", "egress",
              ("declare_subscriber", "declare_liveliness_subscriber"), spaces(role)),
        _rule(f"{role}: its subscriptions", "ingress", ("declare_subscriber",), READS[role]),
        _rule(f"{role}: samples to it", "egress", ("put",), READS[role]),
    ]
    if PUTS[role]:
        rules.append(_rule(f"{role}: its samples", "ingress", ("put",), PUTS[role]))
    if role in TOKEN_DECLARERS:
        rules.append(_rule(f"{role}: its liveliness", "ingress", ("liveliness_token",),
                           (_TOKENS,)))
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


def access_control(roles: tuple[str, ...]) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for a session: default deny, one subject per role
    (its certificate common name), one policy per role with :func:`role_rules`."""
    rules, subjects, policies = [], [], []
    for role in roles:
        mine = role_rules(role)
        rules += mine
        subjects.append({"id": role, "cert_common_names": [role]})
        policies.append({"id": role, "subjects": [role], "rules": [r["id"] for r in mine]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
