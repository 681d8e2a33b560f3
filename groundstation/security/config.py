"""A role's Zenoh session security: TLS links, mutual TLS with its certificate, access control."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from groundstation.security.acl import access_control
from groundstation.security.keys import ROLES, check_role, check_security_dir

#: The warning every process prints when it runs without ``--security`` (``--insecure``).
INSECURE_WARNING = "WARNING: --insecure: Zenoh traffic unauthenticated and unencrypted"


def tls_section(role: str, security_dir: str | Path) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` section for ``role``: the CA, the role's certificate and
    key for listening and for connecting, mutual TLS on.

    ``verify_name_on_connect`` is off: a peer is reached at whatever LAN address it has,
    which no certificate of ``keys init`` names; the chain is still verified against the CA
    and the role is read from the certificate's common name by the access control.
    """
    d = check_security_dir(security_dir, (check_role(role),))
    cert, key = str(d.cert(role).resolve()), str(d.key(role).resolve())
    return {"root_ca_certificate": str(d.ca_cert.resolve()), "enable_mtls": True,
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key,
            "verify_name_on_connect": False, "close_link_on_expiration": True}


def zenoh_config_for(role: str, security_dir: str | Path) -> dict[str, Any]:
    """The Zenoh configuration sections that secure a session of ``role``.

    Parameters
    ----------
    role : str
        One of :data:`~groundstation.security.keys.ROLES`.
    security_dir : str or Path
        A folder written by ``groundstation keys init`` (needs the CA certificate and the
        role's certificate and key; checked).

    Returns
    -------
    dict
        ``{config path: value}`` to insert into the session's configuration:
        ``transport/link/tls`` (:func:`tls_section`) and ``access_control``
        (:func:`~groundstation.security.acl.access_control` over every role). Pass it as
        ``security=`` to :func:`groundstation.transport.zenoh_link.open_session`, which
        then listens on ``tls/127.0.0.1:0`` by default.

    Raises
    ------
    SecurityError
        An unknown role or a bad security folder (one line).
    """
    return {"transport/link/tls": tls_section(role, security_dir),
            "access_control": access_control(ROLES)}
