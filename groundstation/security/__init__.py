"""Zenoh security for the drill: certificates per role (``keys init``), TLS, access control.

Public API: :func:`init_security_dir` / :func:`check_security_dir` (``keys.py``),
:func:`zenoh_config_for` (``config.py``), the ACL table (``acl.py``) and
:func:`session_security`, what every process calls before opening its session.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.security.config import INSECURE_WARNING, tls_section, zenoh_config_for
from groundstation.security.keys import (
    ROLES,
    SecurityDir,
    SecurityError,
    check_role,
    check_security_dir,
    init_security_dir,
)

__all__ = ["INSECURE_WARNING", "ROLES", "SecurityDir", "SecurityError", "check_role",
           "check_security_dir", "init_security_dir", "session_security", "tls_section",
           "zenoh_config_for"]


log = logging.getLogger(__name__)


def session_security(role: str, security_dir: str | Path | None,
                     say: Callable[[str], object] = log.warning) -> dict[str, Any] | None:
    """The ``security=`` argument of ``open_session`` for a process of ``role``.

    ``security_dir`` None (no ``--security``, or ``--insecure``): ``say``s
    :data:`INSECURE_WARNING` (default: a logged warning; a process whose first line is read
    by others collects it and logs it after that line) and returns None (plain TCP).
    Raises :class:`SecurityError` for a bad folder.
    """
    if security_dir is None:
        say(INSECURE_WARNING)
        return None
    log.debug("%s: Zenoh over mutual TLS with the certificate from %s", role, security_dir)
    return zenoh_config_for(role, security_dir)
