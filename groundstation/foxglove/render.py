"""A scene :class:`~groundstation.foxglove.frame.Frame` as Foxglove messages, and the wire form
(schema + bytes) of each, shared by the live server and the MCAP recording (no I/O).

Topics: ``/scene`` (``foxglove.SceneUpdate``, frame ``world``: ENU metres, z up), ``/tf``
(``foxglove.FrameTransform`` world -> each vehicle at its believed position), ``/location/<v>``
(``foxglove.LocationFix``), ``/lambda2`` (JSON, :data:`LAMBDA2_SCHEMA`) and ``/log``
(``foxglove.Log``).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from typing import Any

from foxglove import messages as fm

from groundstation.foxglove.frame import Frame, RobotView
from groundstation.protocol.geodesy import enu_to_geodetic

WORLD = "world"
SCENE, TF, LAMBDA2, LOG = "/scene", "/tf", "/lambda2", "/log"
LOCATION_PREFIX = "/location/"
#: Robot sphere diameter (m); the missions' robots stand metres apart.
ROBOT_SIZE_M = 0.35
#: Team colours (RGB), by team index: blue, orange, green, purple.
TEAM_RGB = ((0.2, 0.5, 1.0), (1.0, 0.6, 0.1), (0.2, 0.8, 0.3), (0.7, 0.3, 0.9))
CROSS_RGB = (0.85, 0.85, 0.85)
RED = (1.0, 0.1, 0.1)
#: Distance (m) from which the believed and true positions are joined by a line.
GHOST_LINE_M = 0.01
#: JSON Schema of ``/lambda2`` (draft 2020-12): ``true`` only where truth is known.
LAMBDA2_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "Lambda2",
    "description": "Algebraic connectivity of the two-layer network, BELIEVED (tracks) and TRUE",
    "type": "object",
    "properties": {"t_s": {"type": "number", "description": "mission time (s)"},
                   "believed": {"type": "number", "minimum": 0},
                   "true": {"type": "number", "minimum": 0}},
    "required": ["t_s"], "additionalProperties": False}
_LEVEL = {"debug": fm.LogLevel.Debug, "info": fm.LogLevel.Info, "warning": fm.LogLevel.Warning,
          "error": fm.LogLevel.Error, "fatal": fm.LogLevel.Fatal}


@dataclass(frozen=True)
class Wire:
    """A message as it goes on a channel: schema (name, encoding, bytes) and message bytes."""

    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    data: bytes


@functools.cache
def _proto_schema(cls: type) -> tuple[str, str, bytes]:
    s = cls.get_schema()
    return s.name, s.encoding, bytes(s.data)


def wire(message: Any) -> Wire:
    """The wire form of a rendered message: protobuf with the SDK's FileDescriptorSet, or for
    a dict (``/lambda2``) compact JSON under :data:`LAMBDA2_SCHEMA`."""
    if isinstance(message, dict):
        return Wire("groundstation.Lambda2", "jsonschema", _lambda2_schema_bytes(), "json",
                    json.dumps(message, separators=(",", ":")).encode())
    name, enc, data = _proto_schema(type(message))
    return Wire(name, enc, data, "protobuf", message.encode())


@functools.cache
def _lambda2_schema_bytes() -> bytes:
    return json.dumps(LAMBDA2_SCHEMA).encode()


def _stamp(unix_ns: int) -> fm.Timestamp:
    return fm.Timestamp(unix_ns // 1_000_000_000, unix_ns % 1_000_000_000)


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _pose(p: tuple[float, float, float]) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=p[0], y=p[1], z=p[2]),
                   orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _point(p: tuple[float, float, float]) -> fm.Point3:
    return fm.Point3(x=p[0], y=p[1], z=p[2])


def _sphere(p: tuple[float, float, float], size_m: float, colour: fm.Color) -> fm.SpherePrimitive:
    return fm.SpherePrimitive(pose=_pose(p), size=fm.Vector3(x=size_m, y=size_m, z=size_m),
                              color=colour)


def team_rgb(team_index: int) -> tuple[float, float, float]:
    """Colour of a team (cycles past four teams)."""
    return TEAM_RGB[team_index % len(TEAM_RGB)]


def robot_entity(r: RobotView, stamp: fm.Timestamp) -> fm.SceneEntity:
    """One robot: a team-coloured sphere at its BELIEVED position with its id (and marks) as
    text, a translucent ghost at its TRUE position and a line between them where they differ;
    a red shell while it is marked (spoofed, flooded)."""
    rgb = team_rgb(r.team_index)
    spheres, texts, lines = [], [], []
    here = r.believed_enu_m if r.believed_enu_m is not None else r.true_enu_m
    if r.believed_enu_m is not None:
        spheres.append(_sphere(r.believed_enu_m, ROBOT_SIZE_M,
                               _colour(rgb, 1.0 if r.healthy else 0.4)))
    if r.true_enu_m is not None:
        spheres.append(_sphere(r.true_enu_m, ROBOT_SIZE_M, _colour(rgb, 0.3)))
        if r.believed_enu_m is not None and math.dist(r.believed_enu_m,
                                                      r.true_enu_m) > GHOST_LINE_M:
            lines.append(fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineList, thickness=2.0, scale_invariant=True,
                points=[_point(r.believed_enu_m), _point(r.true_enu_m)],
                color=_colour(RED if r.marks else rgb, 0.8)))
    if here is not None:
        if r.marks:
            spheres.append(_sphere(here, ROBOT_SIZE_M * 1.8, _colour(RED, 0.35)))
        label = r.vehicle_id + "".join(f" {m}" for m in r.marks)
        texts.append(fm.TextPrimitive(
            pose=_pose((here[0], here[1], here[2] + ROBOT_SIZE_M)), billboard=True,
            font_size=14.0, scale_invariant=True, color=_colour(RED if r.marks else (1, 1, 1)),
            text=label))
    return fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"robot/{r.vehicle_id}",
                          spheres=spheres, texts=texts, lines=lines)


def links_entity(frame: Frame, stamp: fm.Timestamp) -> fm.SceneEntity:
    """Every drawn link as a line: alpha and width grow with the weight; a jammed link red,
    a same-team link in the team's colour, a cross-team link light grey."""
    pos = {r.vehicle_id: r.believed_enu_m for r in frame.robots}
    team = {r.vehicle_id: r.team_index for r in frame.robots}
    lines = []
    for link in frame.links:
        rgb = RED if link.jammed else CROSS_RGB if link.cross_team else team_rgb(team[link.a])
        lines.append(fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList, scale_invariant=True,
            thickness=4.0 if link.jammed else 1.0 + 3.0 * link.weight,
            points=[_point(pos[link.a]), _point(pos[link.b])],
            color=_colour(rgb, 1.0 if link.jammed else 0.15 + 0.85 * link.weight)))
    return fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id="links", lines=lines)


def render(frame: Frame, unix_ns: int,
           origin: tuple[float, float, float]) -> list[tuple[str, Any]]:
    """``(topic, message)`` pairs of one frame stamped ``unix_ns``.

    Parameters
    ----------
    frame : Frame
        The scene.
    unix_ns : int
        Stamp of every message (ns since the Unix epoch); a log line keeps its own if it has one.
    origin : tuple of float
        The mission's geodetic origin ``(lat_deg, lon_deg, alt_m)`` for the location fixes.

    Returns
    -------
    list of (str, object)
        ``/scene``, ``/tf`` (one per vehicle with a believed position), ``/location/<v>``,
        ``/lambda2`` (a dict, see :data:`LAMBDA2_SCHEMA`) and one ``/log`` per log line.
    """
    stamp = _stamp(unix_ns)
    entities = [robot_entity(r, stamp) for r in frame.robots
                if r.believed_enu_m is not None or r.true_enu_m is not None]
    entities.append(links_entity(frame, stamp))
    out: list[tuple[str, Any]] = [(SCENE, fm.SceneUpdate(entities=entities))]
    for r in frame.robots:
        p = r.believed_enu_m
        if p is None:
            continue
        out.append((TF, fm.FrameTransform(
            timestamp=stamp, parent_frame_id=WORLD, child_frame_id=r.vehicle_id,
            translation=fm.Vector3(x=p[0], y=p[1], z=p[2]),
            rotation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))))
    for r in frame.robots:
        if r.believed_enu_m is None:
            continue
        lat, lon, alt = enu_to_geodetic(r.believed_enu_m, *origin)
        out.append((LOCATION_PREFIX + r.vehicle_id, fm.LocationFix(
            timestamp=stamp, frame_id=r.vehicle_id, latitude=lat, longitude=lon, altitude=alt,
            color=_colour(team_rgb(r.team_index)))))
    lam: dict[str, float] = {"t_s": frame.t_s}
    if frame.lambda2_believed is not None:
        lam["believed"] = frame.lambda2_believed
    if frame.lambda2_true is not None:
        lam["true"] = frame.lambda2_true
    out.append((LAMBDA2, lam))
    for line in frame.logs:
        out.append((LOG, fm.Log(timestamp=_stamp(line.unix_ns if line.unix_ns is not None
                                                 else unix_ns),
                                level=_LEVEL[line.level], message=line.text,
                                name="groundstation")))
    return out
