"""Which MAVLink systems a simulated UAV takes commands from: ground stations, never a vehicle.

A UAV of the team is MAVLink system k (1..n); the planner is system 255 (a ground
station's id, as QGC and MAVProxy use), and a GCS behind the planner's ``--mavlink-out``
keeps its own id (255 for QGC and MAVProxy, 245 for MAVSDK). A command that claims a
vehicle's system id (its own traffic reflected back, or another vehicle pretending to be
a ground station) is dropped and counted, like ArduPilot's ``SYSID_ENFORCE`` with
``SYSID_MYGCS``: with an explicit list only those systems may command.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

#: Messages that change a vehicle's state or would once it handled them (commands, setpoints,
#: mode, parameters, mission and file writes, manual control); reads and pings are not here.
COMMAND_MESSAGES = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET", "SET_MODE", "PARAM_SET",
    "PARAM_EXT_SET", "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST", "FILE_TRANSFER_PROTOCOL",
    "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "SET_HOME_POSITION", "SET_GPS_GLOBAL_ORIGIN"})


@dataclass(frozen=True)
class CommandSources:
    """Who may command: ``gcs_sysids`` only, when given; otherwise any system id that is no
    vehicle of the team (``vehicle_sysids``) and not 0 (the broadcast id, no sender's)."""

    vehicle_sysids: frozenset[int]
    gcs_sysids: frozenset[int] | None = None

    @classmethod
    def of(cls, vehicle_sysids: Iterable[int],
           gcs_sysids: Iterable[int] | None = None) -> CommandSources:
        """Sources of a team whose vehicles are ``vehicle_sysids`` (``gcs_sysids``: the only
        ground stations, e.g. ``--gcs-sysid``; None: any non-vehicle id)."""
        return cls(frozenset(vehicle_sysids), None if gcs_sysids is None else frozenset(gcs_sysids))

    def allows(self, name: str, system_id: int) -> bool:
        """Whether message ``name`` from ``system_id`` may be acted on."""
        if name not in COMMAND_MESSAGES:
            return True
        if self.gcs_sysids is not None:
            return system_id in self.gcs_sysids
        return system_id != 0 and system_id not in self.vehicle_sysids


def parse_sysids(text: str) -> frozenset[int]:
    """``"255,245"`` -> {255, 245}; ValueError naming the flag for anything but ids 1..255."""
    out = set()
    for part in text.split(","):
        s = part.strip()
        if not s.isdigit() or not 1 <= int(s) <= 255:
            raise ValueError(f"--gcs-sysid: {part.strip()!r} is no MAVLink system id (1..255)")
        out.add(int(s))
    return frozenset(out)
