"""What a planner needs from its team's C2 link, whatever the protocol (MAVLink, MAVSDK, Zenoh)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from groundstation.protocol.vocab import Vec3


@dataclass(frozen=True)
class Track:
    """The latest telemetry of one own vehicle, as the planner received it.

    ``position_enu_m`` is the vehicle's navigation estimate in mission ENU metres
    (x east, y north, z up), ``neighbours`` the radios it reports hearing
    ``{vehicle_id: link quality}``, ``mode`` one of hold/offboard/takeoff/land/landed,
    ``received_s`` the planner's own monotonic receive time in seconds (staleness is
    judged on it, never on the vehicle's clock).
    """

    vehicle_id: str
    position_enu_m: Vec3
    velocity_enu_m_s: Vec3
    neighbours: Mapping[str, float]
    mode: str
    armed: bool
    received_s: float
    extra: Mapping[str, float] = field(default_factory=dict)


class TeamLink(Protocol):
    """A team's command-and-control link. Implementations do their I/O in background
    threads; every method returns promptly and never raises on network trouble (it is
    reported by :meth:`problems`)."""

    team: str
    vehicles: tuple[str, ...]

    def start(self) -> None:
        """Open sockets/sessions and begin receiving telemetry."""

    def tracks(self) -> dict[str, Track]:
        """Latest track per vehicle heard so far (of any age)."""

    def engage(self, vehicle_id: str) -> None:
        """Ask the vehicle to arm and enter offboard (idempotent; resend freely)."""

    def send_setpoint(self, vehicle_id: str, position_enu_m: Vec3) -> None:
        """Send one position setpoint (offboard needs a steady stream of them)."""

    def problems(self) -> list[str]:
        """Plain-language problems seen so far, e.g. rejected commands or a signing
        mismatch ("uav1: telemetry signature does not verify: wrong signing key?")."""

    def close(self) -> None:
        """Stop threads, close sockets/sessions; safe to call twice."""
