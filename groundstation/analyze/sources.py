"""What `groundstation analyze` reads: its flags (AnalyzeConfig), the logs found in the paths it is
given (Sources), the mission, and every log read onto one time base."""

from __future__ import annotations

import argparse
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.analyze.logdata import LogData, merge, rebase
from groundstation.mission import Mission, load_mission
from groundstation.model.links import LinkModel, LinkParams
from groundstation.protocol.flags import check

log = logging.getLogger(__name__)

#: What a run folder holds that analyze reads.
RUN_FILES = ("results.json", "drill.mcap", "uav/*.tlog", "*/*.tlog", "*.tlog")


class AnalyzeError(ValueError):
    """Bad input to analyze: the message names the file (or flag) and the reason."""


@dataclass(frozen=True, kw_only=True)
class AnalyzeConfig:
    """What to analyse and how, validated once (:class:`AnalyzeError` names the flag)."""

    paths: tuple[Path, ...]
    mission_path: Path | None = None
    out_dir: Path | None = None
    links: LinkModel | None = None
    origin_lla: tuple[float, float, float] | None = None
    rate_hz: float = 2.0
    csv: bool = False
    quality_noise: float | None = None
    lost_after_s: float = 3.0

    def __post_init__(self) -> None:
        if not self.paths:
            raise AnalyzeError("give at least one PATH (a run folder, .tlog or .mcap file)")
        try:
            check("--rate", self.rate_hz)
            check("--quality-noise", self.quality_noise, optional=True)
        except ValueError as exc:
            raise AnalyzeError(str(exc)) from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> AnalyzeConfig:
        return cls(paths=tuple(args.paths), mission_path=args.mission, out_dir=args.out,
                   links=parse_links(args.links) if args.links else None,
                   origin_lla=parse_origin(args.origin) if args.origin else None,
                   rate_hz=args.rate, csv=args.csv, quality_noise=args.quality_noise)


def parse_links(specs: Sequence[str]) -> LinkModel:
    """``same_team=RHO1,RHO2,ALPHA cross_team=RHO1,RHO2,ALPHA`` (metres, metres, -)."""
    laws: dict[str, LinkParams] = {}
    for spec in specs:
        name, _, values = spec.partition("=")
        if name not in ("same_team", "cross_team") or not values:
            raise AnalyzeError(f"--links: {spec!r} is not same_team=RHO1,RHO2,ALPHA or "
                               "cross_team=RHO1,RHO2,ALPHA")
        try:
            r1, r2, a = (float(x) for x in values.split(","))
            if not a > 0:  # 0 is a step: a quality then says nothing of the range
                raise ValueError(f"ALPHA must be > 0, got {a}")
            laws[name] = LinkParams(r1, r2, a)
        except ValueError as exc:
            raise AnalyzeError(f"--links: {spec!r}: {exc}") from None
    if "same_team" not in laws:
        raise AnalyzeError("--links needs same_team=RHO1,RHO2,ALPHA (cross_team defaults to it)")
    return LinkModel(laws["same_team"], laws.get("cross_team", laws["same_team"]))


def parse_origin(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (degrees, degrees, metres)."""
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise AnalyzeError(f"--origin must be LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise AnalyzeError(f"--origin out of range: {text!r}")
    return lat, lon, alt


@dataclass
class Sources:
    """The files found under the PATHs, and a drill's results document if one was there."""

    tlogs: list[Path] = field(default_factory=list)
    mcaps: list[Path] = field(default_factory=list)
    results: dict | None = None
    results_path: Path | None = None


def discover(paths: Sequence[Path]) -> Sources:
    """Sort PATHs into tlogs, MCAPs and a run folder's results.json (one line per problem)."""
    found = Sources()
    for p in paths:
        if p.is_dir():
            res = p / "results.json"
            if res.exists():
                try:
                    found.results, found.results_path = json.loads(res.read_text()), res
                except (OSError, ValueError) as exc:
                    raise AnalyzeError(f"{res}: not a readable results document ({exc})") from None
            found.mcaps += sorted(p.glob("drill.mcap"))
            found.tlogs += sorted({*p.glob("*.tlog"), *p.glob("*/*.tlog")})
            if not (found.mcaps or found.tlogs):
                raise AnalyzeError(f"{p}: no .tlog or drill.mcap in this folder")
        elif p.suffix == ".tlog" and p.is_file():
            found.tlogs.append(p)
        elif p.suffix == ".mcap" and p.is_file():
            found.mcaps.append(p)
        elif not p.exists():
            raise AnalyzeError(f"{p}: no such file or folder")
        else:
            raise AnalyzeError(f"{p}: not a run folder, .tlog or .mcap file")
    return found


def find_mission(cfg: AnalyzeConfig, src: Sources) -> Mission | None:
    """``--mission``, else the mission the drill ran (its results' ``mission_file``)."""
    if cfg.mission_path is not None:
        return load_mission(cfg.mission_path)
    if src.results and src.results.get("mission_file"):
        rel = Path(src.results["mission_file"])
        for cand in (rel, src.results_path.parent / rel.name if src.results_path else rel):
            if cand.exists():
                return load_mission(cand)
        raise AnalyzeError(f"{src.results_path}: the drill's mission {rel} is not found from "
                           "here: give it with --mission")
    return None


def vehicle_namer(mission: Mission | None, tlog: Path) -> Callable[[int], tuple[str, str] | None]:
    """How a tlog's MAVLink system ids become vehicles: a file named after a mission vehicle
    (a drill's ``uav3.tlog``) holds that vehicle; else the mission's MAVLink team in system
    id order (system id k is its k-th vehicle, as the simulator numbers them); else
    ``mav<sysid>`` in team ``mav``."""
    if mission is not None:
        for team in mission.teams:
            if tlog.stem in team.vehicle_ids:
                return lambda sid, v=tlog.stem, t=team.name: (v, t) if sid < 250 else None
        mav = [t for t in mission.teams if t.transport == "mavlink"]
        if len(mav) == 1:
            ids = mav[0].vehicle_ids
            return lambda sid: (ids[sid - 1], mav[0].name) if 1 <= sid <= len(ids) else None
    return lambda sid: (f"mav{sid}", "mav") if sid < 250 else None


def load(cfg: AnalyzeConfig, src: Sources, mission: Mission | None) -> LogData:
    """Read every log onto one time base (mission seconds when a drill's t0 is known)."""
    from groundstation.analyze.mcap_read import read_mcap
    from groundstation.analyze.tlog_read import read_tlog

    origin = cfg.origin_lla
    if origin is None and mission is not None:
        o = mission.origin
        origin = (o.lat_deg, o.lon_deg, o.alt_m)
    parts = []
    ids = mission.vehicle_ids if mission is not None else ()
    for path in src.tlogs:
        log.info("reading %s", path)
        part = read_tlog(path, vehicle_of=vehicle_namer(mission, path), origin_lla=origin,
                         vehicle_ids=ids)
        t0 = (src.results or {}).get("t0_wall")
        if t0 is not None:
            part = rebase(part, float(t0), float(src.results.get("speedup", 1.0)))
        parts.append(part)
    for path in src.mcaps:
        log.info("reading %s", path)
        parts.append(read_mcap(path, picture_vehicles=not src.tlogs))
    try:
        return merge(parts)
    except ValueError:
        raise AnalyzeError(
            f"{src.results_path or src.tlogs[0]}: the tlogs are on Unix time and drill.mcap on "
            "mission time, and no t0_wall joins them (results.json of a drill older than "
            "this version, or none): analyse the tlogs and the MCAP separately") from None
