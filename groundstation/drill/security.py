"""The drill's security: which folder, the hub's endpoint, the bundle each child is given."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.mission import Mission
from groundstation.security import KeysDir, Scope, session_security
from groundstation.security.config import write_role_configs
from groundstation.security.keys import TEAM_KEY, init_security_dir

log = logging.getLogger(__name__)

#: The security folder a drill creates in its run folder when no ``--security`` is given.
RUN_SUBDIR = "security"


@dataclass(frozen=True)
class DrillSecurity:
    """A drill's ``keys init`` folder (None: ``--insecure``) and what follows from it: each
    child is given its own role's bundle ``DIR/<role>`` only."""

    dir: Path | None

    def hub(self, port: int) -> str:
        """The drill's own listen endpoint, which every child connects to."""
        return f"{'tls' if self.dir is not None else 'tcp'}/127.0.0.1:{port}"

    def child_args(self, role: str) -> list[str]:
        """``--security DIR/<role>`` for a child of ``role`` (none when insecure)."""
        return ["--security", str(KeysDir(self.dir).bundle(role))] if self.dir is not None else []

    def team_key(self, role: str) -> Path | None:
        """The MAVLink team key in ``role``'s bundle (None when insecure: the drill writes one)."""
        return KeysDir(self.dir).bundle(role) / TEAM_KEY if self.dir is not None else None

    def session(self, mission: Mission) -> dict[str, Any] | None:
        """The ``security=`` of the drill's own session (role ``drill``, its bundle), in the
        mission's scope; warns when insecure."""
        bundle = KeysDir(self.dir).bundle("drill") if self.dir is not None else None
        return session_security("drill", bundle, scope=Scope.of(mission.teams))


def drill_security(security_dir: Path | None, insecure: bool, out: Path) -> DrillSecurity:
    """``--insecure``: none; ``--security DIR``: that ``keys init`` folder (checked when the
    config was); else a folder of bundles in ``out/security`` whose CA key is never written
    (reused when a previous run left it valid)."""
    if insecure:
        return DrillSecurity(None)
    if security_dir is not None:
        if KeysDir(security_dir).has_ca_key:
            log.warning("%s holds the CA key (ca/ca.key): no process of a drill needs it; keep "
                        "it offline", security_dir / "ca")
        return DrillSecurity(security_dir.resolve())
    d, _ = init_security_dir(out / RUN_SUBDIR, keep_ca=False)
    write_role_configs(d.path)  # zenoh-<role>.json5 in each bundle, for tools other than ours
    return DrillSecurity(d.path.resolve())


#: The counters of a UAV planner's security file that are security events, per vehicle
#: link and per forward (the others count traffic: accepted, relayed, unreachable...).
PLANNER_VEHICLE_EVENTS = ("unsigned", "bad_signature", "replayed", "stale_stream", "malformed")
PLANNER_FORWARD_EVENTS = ("refused_unsigned", "refused_reflected", "refused_bad_signature",
                          "refused_replayed", "malformed")


def _counts(doc: Any) -> dict[str, int]:
    """The security events of one child's report: a simulator's or adversary's flat
    ``{"security": {name: count}}``, or a planner's per vehicle and per forward."""
    sec = doc.get("security", {}) if isinstance(doc, dict) else {}
    if not isinstance(sec, dict):
        return {}
    out: dict[str, int] = {}
    if "vehicles" in sec or "forwards" in sec:
        for counts in (sec.get("vehicles") or {}).values():
            for k in PLANNER_VEHICLE_EVENTS:
                out[k] = out.get(k, 0) + int(counts.get(k, 0))
        for fwd in sec.get("forwards") or []:
            for k in PLANNER_FORWARD_EVENTS:
                out[f"forward_{k}"] = out.get(f"forward_{k}", 0) + int(fwd.get(k, 0))
        return out
    return {str(k): int(v) for k, v in sec.items()
            if isinstance(v, int | float) and not isinstance(v, bool)}


def security_events(board: Any, children: Iterable[Any]) -> dict[str, dict[str, int]]:
    """Every security counter of a drill, by process: the drill's own (picture and truth
    payloads it refused because their key and body disagree or their values are implausible,
    and malformed ones it dropped) and what each child
    reported in the JSON file at its ``report`` path (:func:`_counts`)."""
    events = {"drill": {"refused_payloads": int(board.picture.refused),
                        "dropped_payloads": int(board.dropped + board.picture.dropped
                                                + board.adversary.dropped)}}
    for refusals in (board.refused, board.signals.refused):  # truth and signals, by reason
        for reason, n in refusals.items():
            events["drill"][f"refused {reason}"] = events["drill"].get(f"refused {reason}", 0) + n
    for c in children:
        path = getattr(c, "report", None)
        if path is None or not Path(path).is_file():
            continue
        try:
            events[c.name] = _counts(json.loads(Path(path).read_text()))
        except (OSError, ValueError, AttributeError, TypeError) as exc:
            log.warning("%s: unreadable report %s: %s", c.name, path, exc)
    return events
