"""Write a variant of a mission file: start positions nudged, or one parameter changed.

Used by ``measure_spread.py`` (the same game from starts moved by ~1e-9 m: a legitimate
variation) and by ``test_golden_simulate.py`` (a changed game, which must fail the golden
comparison). The variant goes through ``groundstation simulate`` like the mission itself.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)  # repr round-trips a float exactly
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string for the plain names of a mission
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def _is_tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(doc: dict, prefix: str = "") -> str:
    """TOML text of a parsed mission (scalars, arrays, tables and arrays of tables)."""
    plain = {k: v for k, v in doc.items() if not isinstance(v, dict) and not _is_tables(v)}
    lines = [f"{k} = {_value(v)}" for k, v in plain.items()]
    for k, v in doc.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", dumps(v, f"{name}.")]
        elif _is_tables(v):
            for table in v:
                lines += ["", f"[[{name}]]", dumps(table, f"{name}.")]
    return "\n".join(lines).strip("\n")


def nudge_starts(doc: dict, scale_m: float, seed: int) -> dict:
    """``doc`` with every free start coordinate moved by uniform noise in +-``scale_m``.

    A coordinate pinned by its team's altitude band (UGVs: z in [0, 0]) stays put.
    """
    rng = np.random.default_rng(seed)
    out = json.loads(json.dumps(doc))
    for team in out["teams"]:
        lo, hi = team["altitude_m"]
        free = np.array([True, True, hi > lo])
        pos = np.array(team["positions"], dtype=float)
        pos += rng.uniform(-scale_m, scale_m, pos.shape) * free
        team["positions"] = pos.tolist()
    return out


def write_variant(mission: Path, out: Path, *, nudge_m: float = 0.0, seed: int = 0,
                  game: dict | None = None, teams: dict | None = None,
                  links: dict | None = None) -> Path:
    """Write ``mission`` varied into ``out`` and return it.

    ``nudge_m``: start positions moved by up to this much (seeded by ``seed``); ``game``:
    keys of ``[game]`` replaced; ``teams``: keys replaced in every ``[[teams]]`` table;
    ``links``: law name (``same_team``, ``cross_team``) -> its keys replaced.
    """
    doc = tomllib.loads(mission.read_text())
    if nudge_m:
        doc = nudge_starts(doc, nudge_m, seed)
    doc["game"].update(game or {})
    for team in doc["teams"]:
        team.update(teams or {})
    for law, keys in (links or {}).items():
        doc["links"][law].update(keys)
    out.write_text(dumps(doc) + "\n")
    return out
