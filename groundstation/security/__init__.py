"""Zenoh security for the drill: certificates per role (``keys init``), TLS, access control.

Public API: :func:`init_security_dir` / :func:`check_keys_dir` / :func:`check_bundle`
(``keys.py``), :func:`zenoh_config_for` (``config.py``), the ACL table and its
:class:`Scope` (``acl.py``) and :func:`session_security`, what every process calls before
opening its session.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.security.acl import ANY, Scope
from groundstation.security.config import INSECURE_WARNING, tls_section, zenoh_config_for
from groundstation.security.keys import (
    ROLES,
    Bundle,
    KeysDir,
    SecurityError,
    check_bundle,
    check_keys_dir,
    check_role,
    init_security_dir,
)

__all__ = ["INSECURE_WARNING", "ROLES", "Bundle", "KeysDir", "Scope", "SecurityError",
           "check_bundle", "check_keys_dir", "check_role", "init_security_dir",
           "session_security", "tls_section", "zenoh_config_for"]


log = logging.getLogger(__name__)


def session_security(role: str, bundle: str | Path | None,
                     say: Callable[[str], object] = log.warning,
                     scope: Scope = ANY) -> dict[str, Any] | None:
    """The ``security=`` argument of ``open_session`` for a process of ``role``.

    ``bundle`` is the role's credential bundle (``--security DIR/<role>``), ``scope`` the
    mission's teams and vehicles (:class:`Scope`). ``bundle`` None (no ``--security``, or
    ``--insecure``): ``say``s
    :data:`INSECURE_WARNING` (default: a logged warning; a process whose first line is read
    by others collects it and logs it after that line) and returns None (plain TCP).
    Raises :class:`SecurityError` for a bad folder.
    """
    if bundle is None:
        say(INSECURE_WARNING)
        return None
    log.debug("%s: Zenoh over mutual TLS with the certificate from %s", role, bundle)
    return zenoh_config_for(role, bundle, scope)
