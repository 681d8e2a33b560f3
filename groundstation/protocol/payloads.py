"""Every payload module, imported so that the registry is complete (recorders, docs, schemas)."""

from __future__ import annotations

from groundstation.protocol import picture, sim, swarm
from groundstation.protocol.payload import Spec, registry

MODULES = (swarm, sim, picture)


def all_payloads() -> dict[str, Spec]:
    """Every registered payload by kind, the three key spaces' modules loaded."""
    return registry()
