"""The planner's security file: what its team link refused, for the drill to read.

``<--out>/security_<team>.json``, written atomically (a temporary file, then
``os.replace``) when the planner closes its link::

    {"team": "uav",
     "security": {"signing": true,
                  "vehicles": {"uav1": {"accepted": N, "unsigned": N, ...}, ...},
                  "forwards": [{"url": "udpout://HOST:PORT", "relayed_out": N, ...}]}}

A link that counts nothing of the kind (the MAVSDK or Zenoh links) writes no file.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)


def security_path(out_dir: Path, team: str) -> Path:
    """Where the planner of ``team`` writes its security counters."""
    return Path(out_dir) / f"security_{team}.json"


def write_security_counts(out_dir: Path | None, team: str, link: object) -> Path | None:
    """Write ``link.security_counts()`` under ``"security"`` to :func:`security_path`.

    Parameters
    ----------
    out_dir : Path or None
        The planner's ``--out`` folder; None: nothing is written.
    team : str
        The planner's team.
    link : object
        The team link; one without ``security_counts`` writes nothing.

    Returns
    -------
    Path or None
        The file written; None when there was nothing to write or the write failed
        (logged, never raised: the planner's exit must not fail on it).
    """
    counts = getattr(link, "security_counts", None)
    if out_dir is None or counts is None:
        return None
    path = security_path(out_dir, team)
    tmp = None
    try:
        doc = {"team": team, "security": counts()}
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1, sort_keys=True)
            fh.write("\n")
        os.replace(tmp, path)
    except (OSError, TypeError, ValueError) as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        log.warning("%s planner: cannot write %s: %s", team, path, exc)
        return None
    return path
