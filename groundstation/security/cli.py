"""`groundstation keys init DIR`: write (or check and reuse) a drill's security folder."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``keys`` subcommand and its ``init`` action."""
    s = sub.add_parser(
        "keys", help="security material of a drill: MAVLink team key, CA, a certificate per role",
        description="Write everything a secured drill needs into one folder with owner-only "
                    "permissions: the MAVLink team key (uav.key), a small CA (ca.pem, ca.key) "
                    "and a certificate and key per process role, and a Zenoh configuration file per "
                    "role (zenoh-<role>.json5) for other Zenoh tools (docs/security.md).")
    actions = s.add_subparsers(dest="keys_command", required=True, metavar="ACTION")
    i = actions.add_parser("init", help="create DIR (or check and reuse a valid one)",
                           description="Create DIR (mode 0700) with uav.key, ca.pem, ca.key and "
                                       "<role>.pem/<role>.key (mode 0600) for each role. A DIR "
                                       "whose files are all there and valid is reused as it is; "
                                       "one with missing files or open permissions is an error.")
    i.add_argument("dir", type=Path, metavar="DIR", help="the security folder")


def main(args: argparse.Namespace) -> int:
    """Run ``keys init``; a bad folder raises SecurityError (a ValueError: exit 2)."""
    from groundstation.security import ROLES, init_security_dir
    from groundstation.security.config import write_role_configs

    d, wrote = init_security_dir(args.dir)
    configs = write_role_configs(d.path)
    if wrote:
        print(f"keys init: wrote {d.path}/: uav.key, ca.pem, ca.key and a certificate per role "
              f"({', '.join(ROLES)})")
    else:
        print(f"keys init: {d.path}/ is complete and valid: reused unchanged")
    print(f"keys init: a Zenoh configuration per role: {', '.join(c.name for c in configs)}")
    return 0
