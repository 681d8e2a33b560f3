"""Every Zenoh key expression of the project and the UAV port rule, spelled once (pure).

Four key spaces, one owner each:

- ``swarm/<team>/<vehicle>/{state,setpoint,cmd}`` and the liveliness token
  ``swarm/<team>/<vehicle>``: a Zenoh team's command and control (vehicle <-> its planner);
- ``sim/{truth,beacon,gnss,jam}/...``: the physics bus between simulators (and, for
  scoring, the drill). Planners never read it;
- ``picture/<team>/{track/<vehicle>,plan}``: the common operating picture between
  planners (and whoever eavesdrops: it is not encrypted);
- ``drill/clock`` and the liveliness tokens ``drill/ready/<role>/<name>``: a drill's start
  (each child announces itself ready, the drill then fixes mission time 0 for all).

UAV k (1-based) of a MAVLink team talks on UDP port ``base + k - 1``
(:func:`uav_port`), as PX4 SITL multi-vehicle does (14540, 14541, ...).
"""

from __future__ import annotations

SWARM = "swarm"
SIM = "sim"
PICTURE = "picture"
DRILL = "drill"
#: Everything a drill records.
RECORDED = (f"{SWARM}/**", f"{PICTURE}/**", f"{SIM}/**")
ALL_PICTURE = f"{PICTURE}/**"

# -- swarm/**: a Zenoh team's C2 --------------------------------------------------------
STATE, SETPOINT, CMD, ESTIMATOR = "state", "setpoint", "cmd", "estimator"


def vehicle_key(team: str, vehicle_id: str) -> str:
    """``swarm/<team>/<vehicle>``: the vehicle's liveliness token."""
    return f"{SWARM}/{team}/{vehicle_id}"


def state_key(team: str, vehicle_id: str) -> str:
    """``swarm/<team>/<vehicle>/state``: telemetry (:class:`~groundstation.protocol.swarm.VehicleState`)."""
    return f"{vehicle_key(team, vehicle_id)}/{STATE}"


def estimator_key(team: str, vehicle_id: str) -> str:
    """``swarm/<team>/<vehicle>/estimator``: what its own estimator says of its GNSS fix
    (:class:`~groundstation.protocol.swarm.EstimatorReport`)."""
    return f"{vehicle_key(team, vehicle_id)}/{ESTIMATOR}"


def setpoint_key(team: str, vehicle_id: str) -> str:
    """``swarm/<team>/<vehicle>/setpoint``: position setpoints."""
    return f"{vehicle_key(team, vehicle_id)}/{SETPOINT}"


def cmd_key(team: str, vehicle_id: str) -> str:
    """``swarm/<team>/<vehicle>/cmd``: commands."""
    return f"{vehicle_key(team, vehicle_id)}/{CMD}"


def team_vehicles(team: str) -> str:
    """``swarm/<team>/*``: the liveliness tokens of a team's vehicles."""
    return f"{SWARM}/{team}/*"


def team_channel(team: str, channel: str) -> str:
    """``swarm/<team>/*/<channel>``: one channel (state, estimator, setpoint, cmd) of every
    vehicle."""
    return f"{SWARM}/{team}/*/{channel}"


def parse_vehicle_key(key: str) -> tuple[str, str, str] | None:
    """``swarm/<team>/<vehicle>/<channel>`` -> (team, vehicle, channel); None otherwise."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != SWARM:
        return None
    return parts[1], parts[2], parts[3]


def parse_token_key(key: str) -> tuple[str, str] | None:
    """``swarm/<team>/<vehicle>`` (a liveliness token) -> (team, vehicle); None otherwise."""
    parts = key.split("/")
    if len(parts) != 3 or parts[0] != SWARM:
        return None
    return parts[1], parts[2]


# -- sim/**: the physics bus -------------------------------------------------------------
TRUTH, BEACON, GNSS, JAM, ADVERSARY = "truth", "beacon", "gnss", "jam", "adversary"


def sim_key(channel: str, name: str) -> str:
    """``sim/<channel>/<name>``: truth, beacon and gnss carry a vehicle id, jam a jammer name."""
    return f"{SIM}/{channel}/{name}"


def truth_key(vehicle_id: str) -> str:
    return sim_key(TRUTH, vehicle_id)


def beacon_key(vehicle_id: str) -> str:
    return sim_key(BEACON, vehicle_id)


def gnss_key(vehicle_id: str) -> str:
    return sim_key(GNSS, vehicle_id)


def jam_key(jammer: str) -> str:
    return sim_key(JAM, jammer)


def adversary_key(source: str) -> str:
    """``sim/adversary/<source>``: what an adversary process actually did (for the scorer only)."""
    return sim_key(ADVERSARY, source)


def sim_channel(channel: str) -> str:
    """``sim/<channel>/*`` (``sim/jam/**`` for jamming, whose names may nest)."""
    return f"{SIM}/{channel}/**" if channel == JAM else f"{SIM}/{channel}/*"


def parse_sim_key(key: str) -> tuple[str, str] | None:
    """``sim/<channel>/<name>`` -> (channel, name); None for another key space."""
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != SIM:
        return None
    return parts[1], parts[2]


# -- picture/**: the common operating picture ---------------------------------------------
TRACK, PLAN, ALERT = "track", "plan", "alert"


def track_key(team: str, vehicle_id: str) -> str:
    """``picture/<team>/track/<vehicle>``: a planner's track of its own vehicle."""
    return f"{PICTURE}/{team}/{TRACK}/{vehicle_id}"


def plan_key(team: str) -> str:
    """``picture/<team>/plan``: one plan record per update the team played."""
    return f"{PICTURE}/{team}/{PLAN}"


def alert_key(team: str) -> str:
    """``picture/<team>/alert``: what a team's planner detected (spoofing, jamming, flooding)."""
    return f"{PICTURE}/{team}/{ALERT}"


# -- drill/**: a drill's start (readiness, the mission clock) ---------------------------
CLOCK, READY = "clock", "ready"


def clock_key() -> str:
    """``drill/clock``: the mission clock a drill fixes once every child is ready."""
    return f"{DRILL}/{CLOCK}"


def ready_key(role: str, name: str) -> str:
    """``drill/ready/<role>/<name>``: the liveliness token of a drill's child that is ready
    (``role`` its security role, ``name`` its team or, for an adversary, its source name)."""
    return f"{DRILL}/{READY}/{role}/{name}"


def ready_tokens(role: str = "*") -> str:
    """``drill/ready/<role>/*``: the ready tokens of one role (every role: ``*``)."""
    return ready_key(role, "*")


def space_of(key: str) -> str:
    """The key space (``swarm``, ``sim``, ``picture`` or ``drill``) of a key; '' for none."""
    head = key.split("/", 1)[0]
    return head if head in (SWARM, SIM, PICTURE, DRILL) else ""


# -- MAVLink UDP ports -----------------------------------------------------------------
MAX_PORT = 65535


def uav_port(base_port: int, k: int) -> int:
    """UDP port of UAV ``k`` (1-based, = its MAVLink system id): ``base_port + k - 1``."""
    if k < 1:
        raise ValueError(f"UAV index starts at 1, got {k}")
    port = base_port + k - 1
    if not 0 < port <= MAX_PORT:
        raise ValueError(f"port {port} of UAV {k} (base {base_port}) is not in 1..{MAX_PORT}")
    return port


def uav_ports(base_port: int, count: int) -> tuple[int, ...]:
    """Ports of UAVs 1..count; ValueError naming the range if it does not fit."""
    last = base_port + count - 1
    if count and last > MAX_PORT:
        raise ValueError(f"ports {base_port}..{last} do not fit below {MAX_PORT + 1}")
    return tuple(uav_port(base_port, k) for k in range(1, count + 1))
