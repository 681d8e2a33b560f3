"""A role's Zenoh session security: TLS links, mutual TLS with its certificate, access control."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from groundstation.security.acl import ANY, Scope, access_control
from groundstation.security.keys import ROLES, check_bundle, check_keys_dir

#: The warning every process logs when it runs without ``--security`` (``--insecure``).
INSECURE_WARNING = "--insecure: Zenoh traffic unauthenticated and unencrypted"


def tls_section(role: str, bundle: str | Path) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` section for ``role`` from its bundle: the CA, the
    role's certificate and key for listening and for connecting, mutual TLS on.

    ``verify_name_on_connect`` is off: a peer is reached at whatever LAN address it has,
    which no certificate of ``keys init`` names; the chain is still verified against the CA
    and the role is read from the certificate's common name by the access control.
    """
    b = check_bundle(bundle, role)
    cert, key = str(b.cert.resolve()), str(b.key.resolve())
    return {"root_ca_certificate": str(b.ca_cert.resolve()), "enable_mtls": True,
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key,
            "verify_name_on_connect": False, "close_link_on_expiration": True}


def zenoh_config_for(role: str, bundle: str | Path, scope: Scope = ANY) -> dict[str, Any]:
    """The Zenoh configuration sections that secure a session of ``role``.

    Parameters
    ----------
    role : str
        One of :data:`~groundstation.security.keys.ROLES`.
    bundle : str or Path
        The role's credential bundle, ``DIR/<role>`` of ``groundstation keys init DIR``
        (checked: :func:`~groundstation.security.keys.check_bundle`).
    scope : Scope
        The teams and vehicles of the mission, which narrow each role's rules to what it
        speaks for (empty: ``*``).

    Returns
    -------
    dict
        ``{config path: value}`` to insert into the session's configuration:
        ``transport/link/tls`` (:func:`tls_section`) and ``access_control``
        (:func:`~groundstation.security.acl.access_control` over every role, in
        ``scope``). Pass it as
        ``security=`` to :func:`groundstation.transport.zenoh_link.open_session`, which
        then listens on ``tls/127.0.0.1:0`` by default.

    Raises
    ------
    SecurityError
        An unknown role or a bad security folder (one line).
    """
    return {"transport/link/tls": tls_section(role, bundle),
            "access_control": access_control(ROLES, scope)}


def role_config_file(role: str) -> str:
    """The name of ``role``'s Zenoh configuration file in a security folder."""
    return f"zenoh-{role}.json5"


def write_role_configs(keys_dir: str | Path) -> list[Path]:
    """Write into every bundle of a ``keys init`` folder a whole Zenoh configuration of its
    role (``DIR/<role>/zenoh-<role>.json5``, mode 0600): peer mode, listening on
    ``tls/127.0.0.1:0``, multicast scouting off, the role's TLS section and the access
    control (no mission: ``*`` for teams and vehicles), for tools other than ours
    (``zenoh.Config.from_file``; our processes build the same, narrowed to the mission,
    from ``--security DIR/<role>``). Paths in it are the bundle's, absolute: write them
    again where a bundle is copied to (``groundstation keys init`` on the copy)."""
    folder = check_keys_dir(keys_dir).path
    written = []
    for role in ROLES:
        bundle = folder / role
        doc = {"mode": "peer", "listen": {"endpoints": ["tls/127.0.0.1:0"]},
               "scouting": {"multicast": {"enabled": False}},
               "transport": {"link": {"tls": tls_section(role, bundle)}},
               "access_control": access_control(ROLES)}
        path = bundle / role_config_file(role)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=1)
        os.chmod(path, 0o600)
        written.append(path)
    return written
