"""``sim-vehicles`` entry point: ``uav`` and ``ugv`` simulator subcommands (thin dispatch)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from groundstation.attack_kinds import PLAYS
from groundstation.protocol import logs

USAGE = """usage: sim-vehicles {uav,ugv,spoofer,jammer} MISSION [options]

Simulated vehicles for SITL drills; every process is its own OS process.

subcommands:
  uav   the mission's MAVLink team (UAVs): MAVLink 2 over UDP, physics bus sim/** on Zenoh
  ugv   the mission's Zenoh team (UGVs): swarm/<team>/<id>/{state,setpoint,cmd} on Zenoh
  spoofer  a GPS spoofer on the physics bus (counterfeit GNSS on one vehicle)
  jammer   a jammer on the physics bus (one radio link, or one robot's mesh radio)

Run `sim-vehicles SUBCOMMAND --help` for its options; every subcommand takes
--log-level {debug,info,warning,error} (diagnostics on stderr; default info).
"""

#: The simulators, then each attack kind's adversary process (``sim_vehicles/adversary/<name>.py``,
#: named by its row of the attack table).
SUBCOMMANDS = {"uav": "sim_vehicles.uav.sim", "ugv": "sim_vehicles.ugv",
               **{p.adversary: f"sim_vehicles.adversary.{p.adversary}" for p in PLAYS.values()}}


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``argv`` (default ``sys.argv[1:]``) to a subcommand's ``main``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE, end="")
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"sim-vehicles: error: unknown subcommand {name!r} "
              f"(choose from {', '.join(SUBCOMMANDS)})",
              file=sys.stderr)
        return 2
    try:
        logs.configure(logs.level_in(rest))
    except logs.LogLevelError as exc:
        print(f"sim-vehicles {name}: error: {exc}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(SUBCOMMANDS[name])
    except ModuleNotFoundError as exc:
        if exc.name != SUBCOMMANDS[name]:
            raise
        print(f"sim-vehicles: error: the {name} simulator ({SUBCOMMANDS[name]}) is not "
              "installed in this build", file=sys.stderr)
        return 1
    return int(module.main(rest))


if __name__ == "__main__":
    sys.exit(main())
