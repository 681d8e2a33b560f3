"""`groundstation keys init DIR`: write (or check and reuse) a drill's security folder."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``keys`` subcommand and its ``init`` action."""
    s = sub.add_parser(
        "keys", help="security material of a drill: a CA and one credential bundle per role",
        description="Write everything a secured drill needs into one folder with owner-only "
                    "permissions: a small CA in DIR/ca/ (ca.pem, ca.key: keep it offline, no "
                    "process needs it) and one bundle per process role in DIR/<role>/ (ca.pem, "
                    "<role>.pem, <role>.key, the MAVLink team key uav.key for uav-planner and "
                    "uav-sim only, and zenoh-<role>.json5 for other Zenoh tools). Give each "
                    "process its own bundle: --security DIR/<role>; a drill takes DIR "
                    "(docs/security.md).")
    actions = s.add_subparsers(dest="keys_command", required=True, metavar="ACTION")
    i = actions.add_parser("init", help="create DIR (or check and reuse a valid one)",
                           description="Create DIR and its subfolders (mode 0700, files 0600): "
                                       "DIR/ca/ and DIR/<role>/ for each role. A DIR whose "
                                       "bundles are all there and valid is reused as it is; one "
                                       "with missing files or open permissions is an error.")
    i.add_argument("dir", type=Path, metavar="DIR", help="the security folder")


def main(args: argparse.Namespace) -> int:
    """Run ``keys init``; a bad folder raises SecurityError (a ValueError: exit 2)."""
    from groundstation.security import ROLES, init_security_dir
    from groundstation.security.config import write_role_configs

    d, wrote = init_security_dir(args.dir)
    configs = write_role_configs(d.path)
    if wrote:
        print(f"keys init: wrote {d.path}/: the CA in ca/ (keep it offline) and one bundle per "
              f"role ({', '.join(ROLES)}): give each process its own, --security {d.path}/<role>")
    else:
        print(f"keys init: {d.path}/ is complete and valid: reused unchanged")
    print(f"keys init: a Zenoh configuration per role: {', '.join(c.name for c in configs)}")
    return 0
