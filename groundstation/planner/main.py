"""Entry point of one planner process (`groundstation plan`): open the transports, run a
:class:`~groundstation.planner.process.PlannerProcess` until its last update, close everything."""

from __future__ import annotations

import logging
import signal
import time
from dataclasses import replace

from groundstation.mission import Mission, TeamConfig, load_mission
from groundstation.planner.config import PlanConfig, PlanConfigError
from groundstation.planner.security_counts import write_security_counts
from groundstation.protocol.clock import PENDING_T0_LEAD_S, MissionClock
from groundstation.recording import TlogTap
from groundstation.security import Scope, session_security
from groundstation.transport.c2 import C2Spec, GeoOrigin, Tap, open_team_link, resolve_kind
from groundstation.transport.drill_link import DrillLink
from groundstation.transport.zenoh_link import open_session

log = logging.getLogger(__name__)


def c2_spec(mission: Mission, team: TeamConfig, cfg: PlanConfig, clock: MissionClock,
            tap: Tap | None = None) -> C2Spec:
    """The C2 spec of ``team`` for this planner (the signing key read from ``cfg.signing_key``)."""
    from groundstation.protocol.mavlink_codec import load_signing_key

    key = load_signing_key(cfg.signing_key) if cfg.signing_key else None
    o = mission.origin
    return C2Spec(team=team.name, transport=team.transport, vehicle_ids=team.vehicle_ids,
                  mission_vehicle_ids=mission.vehicle_ids,
                  origin=GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m), address=cfg.mavlink_gcs,
                  signing_key=key if team.transport == "mavlink" else None,
                  mission_now_s=clock.now_s, speedup=clock.speedup, tap=tap,
                  forward=cfg.mavlink_out, box=mission.box())


def run(cfg: PlanConfig) -> int:
    """Run one planner until its last update; 0 on success, 130 when interrupted."""
    mission = load_mission(cfg.mission_path)
    team = mission.team(cfg.team)
    kind = resolve_kind(cfg.c2, team.name, team.transport)  # bad input before opening anything
    if cfg.mavlink_out and kind.name != "pymavlink":
        raise PlanConfigError(f"--mavlink-out needs a MAVLink team on --c2 pymavlink (team "
                              f"{team.name} runs {kind.name})")
    role = "uav-planner" if team.transport == "mavlink" else "ugv-planner"
    warnings: list[str] = []  # said after the start line, which callers wait for
    security = session_security(role, cfg.security_dir, warnings.append,  # bad bundle: exit 2
                                Scope.of(mission.teams))
    # started by a drill: mission time 0 far ahead until the drill's clock is adopted
    clock = MissionClock(cfg.speedup, time.time() + PENDING_T0_LEAD_S
                         if cfg.t0_from_drill else cfg.t0_wall)
    spec = c2_spec(mission, team, cfg, clock)  # reads the key: a bad key file is bad input
    from groundstation.planner.process import PlannerProcess  # the solver: after bad input

    if cfg.out_dir:
        cfg.out_dir.mkdir(parents=True, exist_ok=True)
    tlogs = TlogTap(cfg.out_dir, team.vehicle_ids) if cfg.out_dir and kind.taps_raw else None
    session = link = proc = scene = drill = None
    old = {}
    try:
        session = open_session(list(cfg.zenoh_listen) or None, list(cfg.zenoh_connect) or None,
                               cfg.zenoh_mode, security)
        if cfg.foxglove:  # that operator's picture (picture/**: every team's tracks, no truth)
            from groundstation.foxglove.hook import SceneFeed
            from groundstation.protocol.keys import ALL_PICTURE

            scene = SceneFeed(mission, session, None, cfg.foxglove,
                              f"groundstation plan {mission.name} ({team.name})", (ALL_PICTURE,),
                              say=lambda s: print(s, flush=True))
        spec = replace(spec, tap=tlogs)
        link = open_team_link(kind.name, spec, session=session)
        if cfg.t0_from_drill:
            drill = DrillLink(session, role, team.name, cfg.speedup,
                              say=lambda s: print(f"{cfg.team} planner: {s}", flush=True))
        proc = PlannerProcess(mission, cfg, link, session, clock, say=lambda s: print(s, flush=True),
                              drill=drill)
        stop = proc.stop
        old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        link.start()
        t0 = "from the drill" if cfg.t0_from_drill else f"{clock.t0_wall:.3f}"
        print(f"{cfg.team} planner: {len(proc.own)} vehicles, speedup {cfg.speedup}, t0 {t0}",
              flush=True)
        for w in warnings:
            log.warning(w)
        return proc.run(cfg.updates or mission.game.updates)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if scene is not None:
            scene.close()
        if proc is not None:
            proc.close()
        if drill is not None:
            drill.close()
        if link is not None:
            link.close()
            write_security_counts(cfg.out_dir, team.name, link)
        if session is not None:
            session.close()
        if tlogs is not None:
            tlogs.close()
