"""Vocabularies of the wire (``StrEnum``: each member is its own wire string) and the vector type."""

from __future__ import annotations

from enum import StrEnum

#: An ENU vector in metres (or m/s) about the mission origin: (x east, y north, z up).
Vec3 = tuple[float, float, float]


class Mode(StrEnum):
    """A vehicle's flight/drive mode as every C2 link reports it (``Track.mode``,
    ``VehicleState.mode``). UGVs use HOLD and OFFBOARD; UAVs may also use the others."""

    HOLD = "hold"          # hold the position estimate captured on entry (PX4 Hold/Loiter)
    OFFBOARD = "offboard"  # follow the streamed setpoint
    TAKEOFF = "takeoff"    # climb to the takeoff altitude, then HOLD
    LAND = "land"          # descend to home altitude, then LANDED and disarm
    LANDED = "landed"      # on the ground, disarmed
    OTHER = "other"        # reported by a C2 link for a mode outside this list (PX4 MISSION, RTL)


class CommandKind(StrEnum):
    """Commands of a Zenoh team's ``swarm/<team>/<vehicle>/cmd`` channel."""

    ARM = "arm"
    DISARM = "disarm"
    HOLD = "hold"
    OFFBOARD = "offboard"
