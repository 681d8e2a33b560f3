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


class AdversaryAction(StrEnum):
    """What an adversary process does on the physics bus (``sim/adversary/<source>``)."""

    SPOOF = "spoof"            # counterfeit GNSS on one vehicle's antenna (the paper's GPS attack)
    JAM_LINK = "jam_link"      # noise on one radio link (the paper's jamming)
    FLOOD_NODE = "flood_node"  # one robot's mesh radio flooded (the paper's DoS)


class AlertKind(StrEnum):
    """What a planner detected from telemetry alone (``picture/<team>/alert``)."""

    SPOOFING = "spoofing"  # a fix that disagrees with the radio ranges
    JAMMING = "jamming"    # a link both ends should hear that neither hears
    FLOODING = "flooding"  # a robot that hears no one and no one hears, its C2 still up
