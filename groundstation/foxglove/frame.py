"""One frame of the live scene (pure data): the robots, the links, the log lines and lambda_2
that :class:`~groundstation.foxglove.scene.SceneModel` builds and
:mod:`groundstation.foxglove.render` turns into Foxglove messages."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.protocol.vocab import Vec3


@dataclass(frozen=True)
class RobotView:
    """One robot in a frame: BELIEVED position (its team's track; None: no track yet), TRUE
    position (``sim/truth``; None outside a drill), ``marks`` (SPOOFED, FLOODED) in force."""

    vehicle_id: str
    team: str
    team_index: int
    believed_enu_m: Vec3 | None
    true_enu_m: Vec3 | None
    healthy: bool
    marks: tuple[str, ...]


@dataclass(frozen=True)
class LinkView:
    """A link drawn in a frame: its ends, link-law weight on the believed positions, and
    whether it is jammed (an adversary report or a jamming alert in force)."""

    a: str
    b: str
    weight: float
    jammed: bool
    cross_team: bool


@dataclass(frozen=True)
class LogLine:
    """One line for ``/log``: Unix ns (None: the frame's time), level (:data:`LEVELS`), text."""

    unix_ns: int | None
    level: str
    text: str


@dataclass(frozen=True)
class Frame:
    """What the scene shows at one instant.

    ``t_s`` the latest mission time heard (0 before any sample), ``lambda2_believed`` from
    the tracks (None without any), ``lambda2_true`` from the truth (None without any).
    """

    t_s: float
    robots: tuple[RobotView, ...]
    links: tuple[LinkView, ...]
    lambda2_believed: float | None
    lambda2_true: float | None
    logs: tuple[LogLine, ...]
