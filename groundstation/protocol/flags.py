"""The rules of every numeric command-line flag, in one table, for every process.

``check("--warmup", value)`` returns the value (as float or int) or raises
:class:`FlagError` with one line naming the flag, the rule and the value. The drill, the
planners, the simulators, the adversaries, ``simulate``, ``analyze`` and ``study`` all
check their flags here, so a flag means the same everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The fastest mission clock any process accepts (mission seconds per wall second).
MAX_SPEEDUP = 1000.0


class FlagError(ValueError):
    """A flag's value breaks its rule; the message names the flag."""


@dataclass(frozen=True)
class Rule:
    """A number in ``lo .. hi`` (open ends where said); ``integer`` for counts."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    note: str = ""

    def text(self) -> str:
        """The rule in words, e.g. ``a number in (0, 100]`` or ``an integer >= 1``."""
        kind = "an integer" if self.integer else "a finite number"
        if self.lo is not None and self.hi is not None:
            return (f"{kind} in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{kind} {'>' if self.lo_open else '>='} {self.lo:g}"
        if self.hi is not None:
            return f"{kind} {'<' if self.hi_open else '<='} {self.hi:g}"
        return kind

    def holds(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))


_POSITIVE = Rule(lo=0.0, lo_open=True)
_COUNT = Rule(lo=1, integer=True)
#: Every numeric flag of every command, by name.
RULES: dict[str, Rule] = {
    "--speedup": Rule(lo=0.0, hi=MAX_SPEEDUP, lo_open=True),
    "--warmup": Rule(lo=0.0, lo_open=True,
                     note="the fewest wall seconds from launch to mission time 0"),
    "--ready-timeout": Rule(lo=0.0, lo_open=True, note="wall seconds"),
    "--t0-wall": Rule(lo=0.0, lo_open=True, note="Unix seconds"),
    "--updates": _COUNT,
    "--attack-start": _COUNT,
    "--attack-duration": Rule(lo=0, integer=True, note="0: to the end"),
    "--seed": Rule(lo=0, integer=True),
    "--c2-loss": Rule(lo=0.0, hi=1.0, hi_open=True, note="a probability"),
    "--stale-s": _POSITIVE,
    "--setpoint-timeout": _POSITIVE,
    "--duration": _POSITIVE,
    "--rate": Rule(lo=0.0, hi=100.0, lo_open=True, note="Hz"),
    "--quality-noise": Rule(lo=0.0, hi=1.0, hi_open=True),
    "--missions": _COUNT,
    "--workers": _COUNT,
    "--lost-after": _POSITIVE,
    "--start-update": _COUNT,
    "--duration-updates": _COUNT,
    "--drag-m-s": _POSITIVE,
    "--rate-hz": _POSITIVE,
    "--state-rate-hz": _POSITIVE,
    "--beacon-rate-hz": _POSITIVE,
}


def check(flag: str, value: float | int | None, *, optional: bool = False) -> float | int | None:
    """``value`` if it keeps the rule of ``flag`` (None passes when ``optional``).

    Raises
    ------
    FlagError
        ``"<flag> must be <rule>, got <value>"``; KeyError for a flag without a rule (a bug).
    """
    rule = RULES[flag]
    if value is None:
        if optional:
            return None
        raise FlagError(f"{flag} must be {rule.text()}, got nothing")
    if isinstance(value, bool):
        raise FlagError(f"{flag} must be {rule.text()}, got {value}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FlagError(f"{flag} must be {rule.text()}, got {value!r}") from None
    if not rule.holds(v) or (rule.integer and v != int(v)):
        note = f" ({rule.note})" if rule.note else ""
        raise FlagError(f"{flag} must be {rule.text()}{note}, got {value}")
    return int(v) if rule.integer else v
