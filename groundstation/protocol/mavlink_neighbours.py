"""A vehicle's neighbour table over MAVLink NAMED_VALUE_FLOAT (common dialect), pure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as C  # noqa: N812

#: Name of the entry ``nb_<vehicle id>`` = link quality; ``nb#<k>`` uses the 1-based mission index
#: when ``nb_<id>`` would not fit NAMED_VALUE_FLOAT's 10 characters.
NEIGHBOUR_PREFIX = "nb_"
NEIGHBOUR_INDEX_PREFIX = "nb#"
#: Sent last: the number of entries of the snapshot (same ``time_boot_ms`` for all).
NEIGHBOUR_COUNT = "nb_n"


def _neighbour_name(vehicle_id: str, vehicle_ids: Sequence[str]) -> str:
    name = NEIGHBOUR_PREFIX + vehicle_id
    if len(name) <= 10:
        return name
    return f"{NEIGHBOUR_INDEX_PREFIX}{list(vehicle_ids).index(vehicle_id) + 1}"


def encode_neighbours(time_boot_ms: int, table: Mapping[str, float],
                      vehicle_ids: Sequence[str]) -> list[Any]:
    """NAMED_VALUE_FLOAT messages of one neighbour table ``{id: quality}``, count last."""
    t = time_boot_ms & 0xFFFFFFFF
    msgs = [C.MAVLink_named_value_float_message(t, _neighbour_name(v, vehicle_ids).encode(),
                                                float(q)) for v, q in sorted(table.items())]
    msgs.append(C.MAVLink_named_value_float_message(t, NEIGHBOUR_COUNT.encode(), float(len(table))))
    return msgs


def c_string(name: Any) -> str:
    """A MAVLink char[] field (bytes or str, NUL-padded) as text."""
    if isinstance(name, bytes | bytearray):
        return bytes(name).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(name).split("\0", 1)[0]


@dataclass
class NeighbourAssembler:
    """Rebuilds neighbour tables from NAMED_VALUE_FLOAT messages, per sender system id.

    Feed every NAMED_VALUE_FLOAT; :meth:`feed` returns the complete table
    ``{neighbour id: quality}`` when a snapshot's ``nb_n`` arrives with all of its
    entries, else None. Snapshots missing entries (lost datagrams) are counted.
    """

    vehicle_ids: Sequence[str]
    incomplete: int = 0
    _pending: dict[int, tuple[int, dict[str, float]]] = field(default_factory=dict)

    def feed(self, system_id: int, msg: Any) -> dict[str, float] | None:
        name = c_string(msg.name)
        if not name.startswith((NEIGHBOUR_PREFIX, NEIGHBOUR_INDEX_PREFIX)):
            return None
        t = int(msg.time_boot_ms)
        stamp, entries = self._pending.get(system_id, (t, {}))
        if stamp != t:
            if entries:
                self.incomplete += 1
            stamp, entries = t, {}
        if name == NEIGHBOUR_COUNT:
            self._pending.pop(system_id, None)
            if not math.isfinite(msg.value) or int(msg.value) != len(entries):
                self.incomplete += 1
                return None
            return dict(sorted(entries.items()))
        vid = self._vehicle(name)
        if vid is not None and math.isfinite(msg.value):
            entries[vid] = float(msg.value)
        self._pending[system_id] = (stamp, entries)
        return None

    def _vehicle(self, name: str) -> str | None:
        if name.startswith(NEIGHBOUR_INDEX_PREFIX):
            k = name[len(NEIGHBOUR_INDEX_PREFIX):]
            if k.isdigit() and 1 <= int(k) <= len(self.vehicle_ids):
                return self.vehicle_ids[int(k) - 1]
            return None
        return name[len(NEIGHBOUR_PREFIX):] or None
