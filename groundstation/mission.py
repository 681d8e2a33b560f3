"""Mission files: TOML -> validated frozen dataclasses -> the model's GameSpec (the only reader)."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.model.attacks import AttackKind, TargetShape, attack_model
from groundstation.model.links import LinkModel, LinkParams
from groundstation.model.schedule import WORST, AttackSpec, TeamSchedule, shared_slot
from groundstation.model.spec import (
    EDM_MODES,
    PLANNER_METHODS,
    SDP_MAX_ROBOTS,
    GameSpec,
    Limits,
)
from groundstation.protocol.checks import SPEED_FACTOR, Box

ATTACK_KINDS = tuple(AttackKind)
TRANSPORTS = ("mavlink", "zenoh")
#: The largest noise a mission may set: a plain GNSS receiver's fix is off by 1-3 m, a
#: measured link quality (in [0, 1]) by a few hundredths; ten times that blinds detection.
MAX_GNSS_NOISE_M = 10.0
MAX_QUALITY_NOISE = 0.25
_NAME = re.compile(r"^[a-z][a-z0-9_]*[a-z_]$|^[a-z]$")


class MissionError(ValueError):
    """A mission file is unreadable or invalid; the message names file, key and reason."""


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the mission's ENU frame (WGS-84)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class GameConfig:
    """How the game is played: number of update slots, step bound, clock, tolerance."""

    updates: int
    max_step_m: float
    slot_s: float
    tolerance: float
    retries: int = 4
    edm_condition: bool | str = True
    lmi_subspace: int = 0
    method: str = "auto"


@dataclass(frozen=True)
class TeamConfig:
    """One team: its transport, schedule, geometry constraints and start positions."""

    name: str
    transport: str
    period: int
    offset: int
    min_separation_m: float
    altitude_m: tuple[float, float]
    positions_enu_m: tuple[tuple[float, float, float], ...]
    max_speed_m_s: float = 2.0
    max_accel_m_s2: float = 2.0
    gnss_noise_m: float = 0.02

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        """Ids ``<team><k>`` with k from 1."""
        return tuple(f"{self.name}{k}" for k in range(1, len(self.positions_enu_m) + 1))

    @property
    def schedule(self) -> TeamSchedule:
        return TeamSchedule(self.period, self.offset)

    def plays_in(self, slot: int) -> bool:
        """True if the team plays in 0-based update slot ``slot``."""
        return self.schedule.plays_in(slot)


@dataclass(frozen=True)
class RadioConfig:
    """The simulated radios: ``quality_noise`` is the 1-sigma Gaussian noise (absolute, on
    [0, 1]) of each link quality a receiver measures (``[radio]``, optional)."""

    quality_noise: float = 0.02


@dataclass(frozen=True)
class Mission:
    """A validated mission."""

    name: str
    origin: Origin
    links: LinkModel
    game: GameConfig
    teams: tuple[TeamConfig, ...]
    attacks: tuple[AttackSpec, ...] = ()  # targets as vehicle indices (``vehicle_ids`` order)
    source: str = "<mission>"
    radio: RadioConfig = RadioConfig()

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(v for t in self.teams for v in t.vehicle_ids)

    @property
    def team_of(self) -> tuple[str, ...]:
        """Team name of each vehicle, in ``vehicle_ids`` order."""
        return tuple(t.name for t in self.teams for _ in t.positions_enu_m)

    @property
    def team_index(self) -> np.ndarray:
        return np.array([i for i, t in enumerate(self.teams) for _ in t.positions_enu_m])

    @property
    def positions_enu_m(self) -> np.ndarray:
        """(n, 3) start positions, ENU metres, in ``vehicle_ids`` order."""
        return np.array([p for t in self.teams for p in t.positions_enu_m], dtype=float)

    def team(self, name: str) -> TeamConfig:
        for t in self.teams:
            if t.name == name:
                return t
        raise MissionError(f"{self.source}: teams: no team named {name!r}")

    def box(self) -> Box:
        """Where a payload may put a vehicle of this mission (:func:`groundstation.protocol.checks.check`)."""
        return Box.around(self.positions_enu_m, reach_m=self.game.max_step_m * self.game.updates,
                          max_speed_m_s=SPEED_FACTOR * max(t.max_speed_m_s for t in self.teams))

    def with_attacks(self, attacks: tuple[AttackSpec, ...]) -> Mission:
        return replace(self, attacks=tuple(attacks))

    def game_spec(self) -> GameSpec:
        """What the model plays: the mission in plain tuples, without file or names."""
        teams = self.teams
        return GameSpec(
            vehicle_ids=self.vehicle_ids,
            team_index=tuple(i for i, t in enumerate(teams) for _ in t.positions_enu_m),
            team_names=tuple(t.name for t in teams),
            start_positions_enu_m=tuple(p for t in teams for p in t.positions_enu_m),
            links=self.links,
            limits=Limits(tuple(t.min_separation_m for t in teams),
                          tuple(t.altitude_m for t in teams), self.game.max_step_m),
            schedules=tuple(t.schedule for t in teams),
            updates=self.game.updates, tolerance=self.game.tolerance, retries=self.game.retries,
            edm_condition=self.game.edm_condition, lmi_subspace=self.game.lmi_subspace,
            attacks=self.attacks, gnss_noise_m=tuple(t.gnss_noise_m for t in teams),
            method=self.game.method)


class _Reader:
    """Walks the TOML document, raising MissionError with file and key on any problem."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> MissionError:
        return MissionError(f"{self.source}: {key}: {reason}")

    def table(self, doc: Any, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(doc, dict):
            raise self.fail(key, "expected a table")
        for k in doc:
            if k not in allowed:
                where = f"{key}.{k}" if key else k
                raise self.fail(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in sorted(required):
            if k not in doc:
                raise self.fail(f"{key}.{k}" if key else k, "missing required key")
        return doc

    def number(self, doc: dict, key: str, where: str, *, default: Any = None,
               minimum: float | None = None, positive: bool = False) -> float:
        value = doc.get(key, default)
        name = f"{where}.{key}" if where else key
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(name, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(name, f"must be > 0, got {value}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {value}")
        return float(value)

    def integer(self, doc: dict, key: str, where: str, *, default: Any = None,
                minimum: int = 0) -> int:
        value = doc.get(key, default)
        name = f"{where}.{key}" if where else key
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {value!r}")
        if value < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {value}")
        return int(value)

    def link(self, doc: Any, where: str) -> LinkParams:
        t = self.table(doc, where, {"rho1_m", "rho2_m", "alpha"}, {"rho1_m", "rho2_m", "alpha"})
        rho1 = self.number(t, "rho1_m", where, minimum=0.0)
        rho2 = self.number(t, "rho2_m", where, positive=True)
        alpha = self.number(t, "alpha", where)
        if alpha <= 0:  # 0 is a step: a quality then says nothing of the range
            raise self.fail(f"{where}.alpha", f"must be > 0, got {alpha}")
        if rho1 >= rho2:
            raise self.fail(f"{where}.rho1_m", f"must be < rho2_m ({rho1} >= {rho2})")
        return LinkParams(rho1, rho2, alpha)


_TEAM_KEYS = {"name", "transport", "period", "offset", "min_separation_m", "altitude_m",
              "positions", "max_speed_m_s", "max_accel_m_s2", "gnss_noise_m"}


def _team(r: _Reader, doc: Any, i: int) -> TeamConfig:
    where = f"teams[{i}]"
    t = r.table(doc, where, _TEAM_KEYS,
                {"name", "transport", "min_separation_m", "altitude_m", "positions"})
    name = t["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise r.fail(f"{where}.name", f"expected a lowercase name not ending in a digit, got {name!r}")
    where = f"teams[{i}] ({name})"
    if t["transport"] not in TRANSPORTS:
        raise r.fail(f"{where}.transport", f"expected one of {TRANSPORTS}, got {t['transport']!r}")
    band = t["altitude_m"]
    if (not isinstance(band, list) or len(band) != 2
            or not all(isinstance(b, int | float) and not isinstance(b, bool) for b in band)
            or band[0] > band[1]):
        raise r.fail(f"{where}.altitude_m", f"expected [low, high] with low <= high, got {band!r}")
    pos = t["positions"]
    if not isinstance(pos, list) or not pos:
        raise r.fail(f"{where}.positions", "expected a non-empty list of [x, y, z] in metres")
    points = []
    for j, p in enumerate(pos):
        ok = isinstance(p, list) and len(p) == 3 and all(
            isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in p)
        if not ok:
            raise r.fail(f"{where}.positions[{j}]", f"expected [x, y, z] in metres, got {p!r}")
        if not band[0] - 1e-9 <= p[2] <= band[1] + 1e-9:
            raise r.fail(f"{where}.positions[{j}]",
                         f"z = {p[2]} m is outside altitude_m {band}")
        points.append(tuple(float(c) for c in p))
    sep = r.number(t, "min_separation_m", where, minimum=0.0)
    x = np.array(points)
    for a in range(len(x)):
        for b in range(a + 1, len(x)):
            d = float(np.linalg.norm(x[a] - x[b]))
            if d < sep - 1e-9:
                raise r.fail(f"{where}.positions",
                             f"{name}{a + 1} and {name}{b + 1} are {d:.3f} m apart, "
                             f"closer than min_separation_m = {sep}")
    return TeamConfig(
        name=name, transport=t["transport"],
        period=r.integer(t, "period", where, default=2, minimum=1),
        offset=r.integer(t, "offset", where, default=0, minimum=0),
        min_separation_m=sep, altitude_m=(float(band[0]), float(band[1])),
        positions_enu_m=tuple(points),
        max_speed_m_s=r.number(t, "max_speed_m_s", where, default=2.0, positive=True),
        max_accel_m_s2=r.number(t, "max_accel_m_s2", where, default=2.0, positive=True),
        gnss_noise_m=_at_most(r, t, "gnss_noise_m", where, MAX_GNSS_NOISE_M, default=0.02),
    )


def _attack(r: _Reader, doc: Any, i: int, vehicles: tuple[str, ...], updates: int) -> AttackSpec:
    where = f"attacks[{i}]"
    t = r.table(doc, where, {"kind", "start_update", "duration_updates", "target"},
                {"kind", "start_update"})
    kind = t["kind"]
    if kind not in ATTACK_KINDS:
        raise r.fail(f"{where}.kind", f"expected one of {', '.join(ATTACK_KINDS)}, got {kind!r}")
    start = r.integer(t, "start_update", where, minimum=1)
    if start > updates:
        raise r.fail(f"{where}.start_update", f"{start} is after the last update ({updates})")
    duration = None
    if "duration_updates" in t:
        duration = r.integer(t, "duration_updates", where, minimum=1)
    target = t.get("target", WORST)
    link = attack_model(kind).target is TargetShape.LINK
    if link and target != WORST:
        if (not isinstance(target, list) or len(target) != 2 or target[0] == target[1]
                or not all(isinstance(v, str) for v in target)):
            raise r.fail(f"{where}.target", f"a {kind} target is 'worst' or two vehicle ids, "
                         f"got {target!r}")
        target = (target[0], target[1])
    elif not link and target != WORST and not isinstance(target, str):
        raise r.fail(f"{where}.target", f"expected 'worst' or a vehicle id, got {target!r}")
    names = target if isinstance(target, tuple) else (target,)
    for v in names:
        if v != WORST and v not in vehicles:
            raise r.fail(f"{where}.target", f"unknown vehicle {v!r} (known: {', '.join(vehicles)})")
    if isinstance(target, tuple):
        target = (vehicles.index(target[0]), vehicles.index(target[1]))
    elif target != WORST:
        target = vehicles.index(target)
    return AttackSpec(AttackKind(kind), start, duration, target)


def parse_mission(text: str, source: str = "<mission>") -> Mission:
    """Validate TOML text into a :class:`Mission`; raises :class:`MissionError`."""
    r = _Reader(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{source}: malformed TOML: {exc}") from None
    r.table(doc, "", {"name", "origin", "links", "game", "teams", "attacks", "radio"},
            {"name", "origin", "links", "game", "teams"})
    if not isinstance(doc["name"], str):
        raise r.fail("name", "expected a string")
    o = r.table(doc["origin"], "origin", {"lat_deg", "lon_deg", "alt_m"},
                {"lat_deg", "lon_deg", "alt_m"})
    origin = Origin(r.number(o, "lat_deg", "origin"), r.number(o, "lon_deg", "origin"),
                    r.number(o, "alt_m", "origin"))
    if not (-90 <= origin.lat_deg <= 90 and -180 <= origin.lon_deg <= 180):
        raise r.fail("origin", f"latitude/longitude out of range: {origin}")
    lk = r.table(doc["links"], "links", {"same_team", "cross_team"}, {"same_team", "cross_team"})
    links = LinkModel(r.link(lk["same_team"], "links.same_team"),
                      r.link(lk["cross_team"], "links.cross_team"))
    g = r.table(doc["game"], "game", {"updates", "max_step_m", "slot_s", "tolerance", "retries",
                 "edm_condition", "lmi_subspace", "method"},
                {"updates", "max_step_m", "slot_s", "tolerance"})
    game = GameConfig(
        updates=r.integer(g, "updates", "game", minimum=1),
        max_step_m=r.number(g, "max_step_m", "game", positive=True),
        slot_s=r.number(g, "slot_s", "game", positive=True),
        tolerance=r.number(g, "tolerance", "game", minimum=0.0),
        retries=r.integer(g, "retries", "game", default=4, minimum=0),
        edm_condition=g.get("edm_condition", True),
        lmi_subspace=r.integer(g, "lmi_subspace", "game", default=0, minimum=0),
        method=g.get("method", "auto"),
    )
    if game.method not in PLANNER_METHODS:
        raise r.fail("game.method", f"expected one of {', '.join(PLANNER_METHODS)}, "
                                    f"got {game.method!r}")
    if not isinstance(game.edm_condition, bool) and game.edm_condition not in EDM_MODES:
        raise r.fail("game.edm_condition", f"expected true, false, \"full\", \"reduced\" or "
                                           f"\"off\", got {game.edm_condition!r}")
    if not isinstance(doc["teams"], list) or not doc["teams"]:
        raise r.fail("teams", "expected at least one [[teams]] table")
    teams = tuple(_team(r, t, i) for i, t in enumerate(doc["teams"]))
    names = [t.name for t in teams]
    if len(set(names)) != len(names):
        raise r.fail("teams", f"team names must be unique, got {names}")
    _check_schedule(r, teams)
    robots = sum(len(t.positions_enu_m) for t in teams)
    if game.method == "sdp" and robots > SDP_MAX_ROBOTS:
        raise r.fail("game.method", f'"sdp" with {robots} robots would exhaust memory (at most '
                                    f'{SDP_MAX_ROBOTS}); use "first_order" or "auto"')
    vehicles = tuple(v for t in teams for v in t.vehicle_ids)
    raw_attacks = doc.get("attacks", [])
    if not isinstance(raw_attacks, list):
        raise r.fail("attacks", "expected [[attacks]] tables")
    attacks = tuple(_attack(r, a, i, vehicles, game.updates) for i, a in enumerate(raw_attacks))
    rd = r.table(doc.get("radio", {}), "radio", {"quality_noise"}, set())
    noise = _at_most(r, rd, "quality_noise", "radio", MAX_QUALITY_NOISE, default=0.02)
    return Mission(doc["name"], origin, links, game, teams, attacks, source, RadioConfig(noise))


def _at_most(r: _Reader, doc: dict, key: str, where: str, most: float, default: float) -> float:
    """A noise level in [0, ``most``]: above it the detectors cannot tell a lie from noise."""
    value = r.number(doc, key, where, default=default, minimum=0.0)
    if value > most:
        raise r.fail(f"{where}.{key}", f"must be <= {most:g} (above it no detector can tell a "
                     f"lie from the noise), got {value}")
    return value


def _check_schedule(r: _Reader, teams: tuple[TeamConfig, ...]) -> None:
    clash = shared_slot([t.schedule for t in teams])
    if clash is not None:
        slot, playing = clash
        raise r.fail("teams", f"teams {[teams[i].name for i in playing]} would both play in "
                              f"update {slot + 1}; choose period/offset so that teams never "
                              "share a slot")


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raises :class:`MissionError` naming the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MissionError(f"{p}: not UTF-8 text") from None
    return parse_mission(text, str(p))
