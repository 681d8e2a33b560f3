"""Diagnostics of every process: one line format, one ``--log-level`` flag, set up once.

Both command lines (``groundstation`` and ``sim-vehicles``) call :func:`configure` in their
entry point; modules log through ``logging.getLogger(__name__)``. Diagnostics go to stderr
as ``FORMAT`` lines (e.g. ``2025-05-01 12:00:00,123 WARNING groundstation.planner.process:
uav planner: PROBLEM: ...``); what a user reads (tables, progress, verdicts, summaries) stays
on stdout. The project's loggers take the chosen level; other libraries' stay at WARNING
(``error`` raises theirs too), so ``debug`` shows ours without their chatter.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

#: The line of every diagnostic, in every process.
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
#: ``--log-level`` values, quietest last; DEFAULT keeps warnings and progress chatter visible.
LEVELS = ("debug", "info", "warning", "error")
DEFAULT = "info"
#: The loggers of this project (every module's ``getLogger(__name__)`` is under one).
PROJECT = ("groundstation", "sim_vehicles")
FLAG = "--log-level"
HELP = f"diagnostics on stderr from this level on: {', '.join(LEVELS)} (default {DEFAULT})"


class LogLevelError(ValueError):
    """A bad ``--log-level``; the message is one line naming the flag."""


class _Stderr(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a record comes (a redirect, a test's capture)."""

    def __init__(self) -> None:
        logging.Handler.__init__(self)

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


def check_level(value: str | None) -> str:
    """``value`` as one of :data:`LEVELS` (None: :data:`DEFAULT`), else :class:`LogLevelError`."""
    if value is None:
        return DEFAULT
    level = str(value).lower()
    if level not in LEVELS:
        raise LogLevelError(f"{FLAG} must be one of {', '.join(LEVELS)}, got {value!r}")
    return level


def configure(value: str | None = None) -> str:
    """Send diagnostics from level ``value`` on to stderr as :data:`FORMAT` lines; returns the
    level. Calling it again replaces the previous setup (other handlers are left alone)."""
    level = check_level(value)
    number = getattr(logging, level.upper())
    root = logging.getLogger()
    for h in [h for h in root.handlers if isinstance(h, _Stderr)]:
        root.removeHandler(h)
    handler = _Stderr()
    handler.setFormatter(logging.Formatter(FORMAT))
    root.addHandler(handler)
    root.setLevel(max(number, logging.WARNING))
    for name in PROJECT:
        logging.getLogger(name).setLevel(number)
    return level


def add_flag(parser: argparse.ArgumentParser, *, default: str | None = DEFAULT) -> None:
    """``--log-level`` on ``parser`` and, below it, on every subcommand (whose flag only
    overrides the value when given). The value is checked by :func:`check_level`, so that a
    bad one is one line, not argparse's usage."""
    parser.add_argument(FLAG, default=default if default is not None else argparse.SUPPRESS,
                        metavar="{" + ",".join(LEVELS) + "}", help=HELP)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                add_flag(sub, default=None)


class _Raising(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        raise LogLevelError(message)


def level_in(argv: Sequence[str]) -> str | None:
    """The ``--log-level`` value in ``argv`` (None: not given, or for its own parser to
    refuse), for an entry point that configures logging before its subcommand parses."""
    p = _Raising(add_help=False)
    p.add_argument(FLAG)
    try:
        return p.parse_known_args(list(argv))[0].log_level
    except LogLevelError:
        return None
