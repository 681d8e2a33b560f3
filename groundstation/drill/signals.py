"""What any adversary really put on the physics bus, reported or not (for the scorer).

An adversary the project did not write reports nothing on ``sim/adversary/*``; its signals
still travel on ``sim/gnss/<id>`` (a counterfeit GNSS signal on a vehicle's antenna) and
``sim/jam/<jammer>`` (jammed links, flooded robots), which the drill reads like every
simulator. :class:`SignalLog` keeps the newest signal of each source and says which
attacks they amount to at a mission time, the way the simulators apply them:

- a counterfeit stronger than the sky's signal captures the receiver (``spoofing``) from
  the ``t_s`` of the first of its source's signals that found the receiver free, while each
  next one renews it, until ``until_t_s`` (None: until its source replaces it);
- a jam order is in force the same way: each of its links is a ``jam``, each of its nodes
  a ``dos``.

Only what passes the receivers' checks (:func:`groundstation.protocol.checks.screened`)
counts: what a simulator refuses attacks nobody.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

from groundstation.model.attacks import AttackKind
from groundstation.protocol.checks import Box, Refusals, screened
from groundstation.protocol.sim import GnssSpoof, Jam

#: The sky's GNSS power at a receiver, dBm (the simulators' receiver model): a counterfeit
#: must be stronger to capture it.
SKY_POWER_DBM = -130.0

InForce = tuple[AttackKind, int | tuple[int, int]]


def _captures(g: GnssSpoof) -> bool:
    return g.power_dbm > SKY_POWER_DBM


def _since(prev, t_s: float, effective) -> float:
    """When the signal renewed at ``t_s`` began: ``prev``'s start while ``prev`` was still
    in force at ``t_s``, else ``t_s``."""
    if prev is None:
        return t_s
    msg, since = prev
    live = effective(msg) and (msg.until_t_s is None or t_s < msg.until_t_s)
    return since if live else t_s


class SignalLog:
    """The newest counterfeit GNSS signal per (source, vehicle) and jam order per jammer."""

    def __init__(self, vehicle_ids: Sequence[str], box: Box) -> None:
        self.index = {v: i for i, v in enumerate(vehicle_ids)}
        self.box = box
        self.lock = threading.Lock()
        self.gnss: dict[tuple[str, str], tuple[GnssSpoof, float]] = {}  # newest, since
        self.jams: dict[str, tuple[Jam, float]] = {}
        self.refused = Refusals("drill signal log")

    def on_gnss(self, key: str, payload: bytes) -> None:
        msg, why, detail = screened(GnssSpoof, key, payload, self.box)
        if msg is None:
            self.refused.refuse(key, why, detail)
            return
        with self.lock:
            key_ = (msg.source, msg.vehicle_id)
            self.gnss[key_] = (msg, _since(self.gnss.get(key_), msg.t_s, _captures))

    def on_jam(self, key: str, payload: bytes) -> None:
        msg, why, detail = screened(Jam, key, payload, self.box)
        if msg is None:
            self.refused.refuse(key, why, detail)
            return
        with self.lock:
            self.jams[key] = (msg, _since(self.jams.get(key), msg.t_s, lambda j: True))

    def in_force(self, t_s: float) -> list[InForce]:
        """(kind, target index or index pair) of every attack the bus carries at ``t_s``."""
        def live(since_s: float, until_s: float | None) -> bool:
            return since_s <= t_s and (until_s is None or t_s < until_s)

        out: set[InForce] = set()
        with self.lock:
            spoofs, jams = list(self.gnss.values()), list(self.jams.values())
        for g, since in spoofs:
            if _captures(g) and live(since, g.until_t_s) and g.vehicle_id in self.index:
                out.add((AttackKind.GPS, self.index[g.vehicle_id]))
        for j, since in jams:
            if not live(since, j.until_t_s):
                continue
            for a, b in j.links:
                if a in self.index and b in self.index:
                    i, k = sorted((self.index[a], self.index[b]))
                    out.add((AttackKind.JAM, (i, k)))
            for v in j.nodes:
                if v in self.index:
                    out.add((AttackKind.DOS, self.index[v]))
        return sorted(out, key=str)
