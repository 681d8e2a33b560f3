"""The drill's security: which folder, the hub's endpoint, the flags each child is given."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.security import session_security
from groundstation.security.keys import init_security_dir

#: The security folder a drill creates in its run folder when no ``--security`` is given.
RUN_SUBDIR = "security"


@dataclass(frozen=True)
class DrillSecurity:
    """A drill's security folder (None: ``--insecure``) and what follows from it."""

    dir: Path | None

    def hub(self, port: int) -> str:
        """The drill's own listen endpoint, which every child connects to."""
        return f"{'tls' if self.dir is not None else 'tcp'}/127.0.0.1:{port}"

    @property
    def child_args(self) -> list[str]:
        """``--security DIR`` for every child (none when insecure)."""
        return ["--security", str(self.dir)] if self.dir is not None else []

    @property
    def team_key(self) -> Path | None:
        """The MAVLink team key of the folder (None when insecure: the drill writes one)."""
        return self.dir / "uav.key" if self.dir is not None else None

    def session(self) -> dict[str, Any] | None:
        """The ``security=`` of the drill's own session (role ``drill``); warns when insecure."""
        return session_security("drill", self.dir)


def drill_security(security_dir: Path | None, insecure: bool, out: Path) -> DrillSecurity:
    """``--insecure``: none; ``--security DIR``: that folder (checked when the config was);
    else ``keys init`` into ``out/security`` (reused when a previous run left it valid)."""
    if insecure:
        return DrillSecurity(None)
    if security_dir is not None:
        return DrillSecurity(security_dir.resolve())
    d, _ = init_security_dir(out / RUN_SUBDIR)
    return DrillSecurity(d.path.resolve())
