"""Regenerate the golden results of `simulate --attack all` on the case study.

Run from the repository root: ``.venv/bin/python tests/golden/regenerate.py``. It plays
``groundstation simulate missions/paper_case_study.toml --attack all --no-team-optimal``
and keeps, per run, what a refactoring must not change: every update's ``positions``,
``lambda2``, ``lambda2_before``, ``status`` and ``attack``, and ``converged_at`` (timing
fields are left out). Regenerate only when a change of behaviour is intended, and say so in
the commit; tests/golden/README.md says how the comparison's tolerances were measured.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "missions" / "paper_case_study.toml"
GOLDEN = Path(__file__).with_name("case_study_attack_all.json")
RUNS = ("none", "gps", "jam", "dos")


def essentials(out: Path) -> dict:
    """The golden fields of each run written by `simulate --attack all` into ``out``."""
    runs = {}
    for name in RUNS:
        path = out / "results.json" if name == "none" else out / name / "results.json"
        doc = json.loads(path.read_text())
        runs[name] = {
            "converged_at": doc["converged_at"],
            "lambda2": [u["lambda2"] for u in doc["updates"]],
            "lambda2_before": [u["lambda2_before"] for u in doc["updates"]],
            "positions": [u["positions"] for u in doc["updates"]],
            "attack": [u["attack"] for u in doc["updates"]],
            "status": [u["status"] for u in doc["updates"]],
        }
    return runs


def play(out: Path, mission: Path = MISSION) -> dict:
    """The golden fields of `simulate --attack all --no-team-optimal` on ``mission``."""
    from groundstation.cli import main

    code = main(["simulate", str(mission), "--attack", "all", "--no-team-optimal", "--quiet",
                 "--out", str(out)])
    if code != 0:
        raise SystemExit(f"simulate exited with {code}")
    return essentials(out)


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        runs = play(Path(tmp))
    GOLDEN.write_text(json.dumps({"mission": "missions/paper_case_study.toml",
                                  "command": "simulate --attack all --no-team-optimal",
                                  "runs": runs}, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
