"""A drill's children: their argv (simulators, planners), environment and ready keys."""

from __future__ import annotations

import os
import secrets
import shutil
import sys
from pathlib import Path

from groundstation.drill.config import DrillConfig
from groundstation.drill.security import DrillSecurity
from groundstation.drill.supervise import Child, free_udp_ports
from groundstation.mission import Mission
from groundstation.planner.security_counts import security_path
from groundstation.protocol import keys
from groundstation.security.acl import TRANSPORT_ROLES

#: The children's environment: one BLAS thread each. Five processes share the host's cores
#: and most of them hold the GIL in other threads; a multi-threaded OpenBLAS spins on cores
#: nobody gives it (an eigh of 200 robots took 3 to 6 times as long on a busy 2-core host).
CHILD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
#: The security role of each child by its team's transport (the role the process takes:
#: sim_vehicles' SimConfig.ROLES, the planner's by its team), the first segment of its ready key.
PLANNER_ROLE = {t: roles[0] for t, roles in TRANSPORT_ROLES.items()}
SIM_ROLE = {t: roles[1] for t, roles in TRANSPORT_ROLES.items()}
ADVERSARY_ROLE = "adversary"
INSIDER_ROLE = "insider"  # an adversary who reads the plans too (--insider)


def report_path(out: Path, name: str) -> Path:
    """Where child ``name`` of a drill in ``out`` counts its security events (``--report``)."""
    return out / "logs" / f"{name}.security.json"


def child_env() -> dict[str, str]:
    """The environment of a drill's children: this process's, with :data:`CHILD_ENV` where
    the operator did not set those variables."""
    return CHILD_ENV | dict(os.environ)


def exe(name: str) -> str:
    """The path of console script ``name`` (beside this Python first)."""
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else (shutil.which(name) or name)


def common_args(cfg: DrillConfig, hub: str, role: str,
                security: DrillSecurity | None = None) -> list[str]:
    """The flags every child of a drill gets: the clock (the drill's, once every child is
    ready: ``--t0-from-drill``), the hub, its own bundle ``--security DIR/<role>``, the
    drill's ``--log-level``."""
    return ["--speedup", str(cfg.speedup), "--t0-from-drill", "--zenoh-connect", hub,
            *(security.child_args(role) if security is not None else []),
            "--log-level", cfg.log_level]


def build_children(mission: Mission, cfg: DrillConfig, out: Path, hub: str, updates: int,
                   security: DrillSecurity | None = None) -> list[Child]:
    """The drill's processes: one simulator per team and one planner per team, each with
    its ready key.

    With ``security`` (a folder of bundles) every child gets its own role's bundle
    ``--security DIR/<role>`` and the MAVLink team signs with the ``uav.key`` of its bundle;
    without it the drill writes a fresh key into ``out``.
    """
    def common(transport: str, planner: bool) -> list[str]:
        role = (PLANNER_ROLE if planner else SIM_ROLE)[transport]
        return common_args(cfg, hub, role, security)

    logs = out / "logs"
    children = []
    seeds = {t.name: ["--seed", str(cfg.seed * len(mission.teams) + i)]
             for i, t in enumerate(mission.teams)}  # seed 0: the uav sim's stream is 0
    for team in mission.teams:
        if team.transport != "mavlink":
            continue
        base = free_udp_ports(len(team.positions_enu_m))
        key_args: dict[str, list[str]] = {}  # by role: the key of its own bundle
        if cfg.signing and cfg.c2 == "pymavlink":
            for role in TRANSPORT_ROLES[team.transport]:
                key = security.team_key(role) if security is not None else None
                if key is None:
                    key = out / f"{team.name}.key"
                    if not key.exists():
                        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                        with os.fdopen(fd, "w") as f:
                            f.write(secrets.token_hex(32) + "\n")
                key_args[role] = ["--signing-key", str(key)]
        sim = [exe("sim-vehicles"), "uav", str(mission.source), "--team", team.name,
               "--gcs", f"udpout://127.0.0.1:{base}",
               *key_args.get(SIM_ROLE[team.transport], ["--no-signing"]),
               *seeds[team.name], *common(team.transport, planner=False)]
        if cfg.c2_loss:
            sim += ["--c2-loss", str(cfg.c2_loss)]
        sim += ["--report", str(report_path(out, f"{team.name}-sim")),
                *(["--estimator"] if cfg.estimator else [])]
        if cfg.signing and cfg.c2 == "pymavlink":  # a restarted UAV accepts no replay
            sim += ["--signing-state", str(out / "logs" / f"{team.name}-sim.signing.json")]
        children.append(Child(f"{team.name}-sim", sim, logs / f"{team.name}-sim.log",
                              ready_key=keys.ready_key(SIM_ROLE[team.transport], team.name),
                              report=report_path(out, f"{team.name}-sim")))
        plan = [exe("groundstation"), "plan", str(mission.source), "--team", team.name,
                "--c2", cfg.c2, "--mavlink-gcs", f"udpin://127.0.0.1:{base}",
                *key_args.get(PLANNER_ROLE[team.transport], []),
                "--out", str(out / team.name), "--updates", str(updates),
                *common(team.transport, planner=True)]
        for url in cfg.mavlink_out:
            plan += ["--mavlink-out", url]
        children.append(Child(f"{team.name}-planner", plan, logs / f"{team.name}-planner.log",
                              restartable=cfg.restart_planners, finishes=True,
                              ready_key=keys.ready_key(PLANNER_ROLE[team.transport], team.name),
                              report=security_path(out / team.name, team.name)))
    for team in mission.teams:
        if team.transport != "zenoh":
            continue
        sim = [exe("sim-vehicles"), "ugv", str(mission.source), "--team", team.name,
               *seeds[team.name], *common(team.transport, planner=False),
               "--report", str(report_path(out, f"{team.name}-sim"))]
        if cfg.c2_loss:
            sim += ["--c2-loss", str(cfg.c2_loss)]
        sim += ["--estimator"] if cfg.estimator else []
        children.append(Child(f"{team.name}-sim", sim, logs / f"{team.name}-sim.log",
                              ready_key=keys.ready_key(SIM_ROLE[team.transport], team.name),
                              report=report_path(out, f"{team.name}-sim")))
        plan = [exe("groundstation"), "plan", str(mission.source), "--team", team.name,
                "--out", str(out / team.name), "--updates", str(updates),
                *common(team.transport, planner=True)]
        children.append(Child(f"{team.name}-planner", plan, logs / f"{team.name}-planner.log",
                              restartable=cfg.restart_planners, finishes=True,
                              ready_key=keys.ready_key(PLANNER_ROLE[team.transport], team.name)))
    return children
