"""Regenerate ``tests/data/drill_run``: a short drill's run folder, and what analyze makes of it.

Run from the repository root: ``.venv/bin/python tests/data/regenerate_drill_run.py``. It
plays the case study for 6 updates at speedup 5 with the worst link jammed in updates 3-4
(`groundstation drill ... --attack jam --attack-start 3 --attack-duration 2`), keeps what
`groundstation analyze` reads (results.json, drill.mcap, uav/uav<k>.tlog), then analyses it
and keeps the essentials of analysis.json as ``expected_analysis.json``. The golden test
(tests/golden/test_golden_analyze.py) analyses the checked-in folder and compares. The
drill itself is not reproducible (real processes, real timing); the analysis of its logs
is. Regenerate only when the readers or the analysis change on purpose, and say so in the
commit.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).with_name("drill_run")
MISSION = "missions/paper_case_study.toml"
BIN = Path(sys.executable).parent


def essentials(doc: dict) -> dict:
    """What a change of the readers or the analysis must not change (no paths, no files)."""
    keep = ("time_base", "rate_hz", "vehicles", "teams", "t_s", "lambda2_positions",
            "lambda2_measured", "events", "summary", "plans", "alerts", "truth", "damage")
    return {k: doc[k] for k in keep}


def analyse(run: Path, out: Path) -> dict:
    subprocess.run([str(BIN / "groundstation"), "analyze", str(run), "--mission", MISSION,
                    "--out", str(out)], check=True, cwd=ROOT)
    return json.loads((out / "analysis.json").read_text())


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        subprocess.run([str(BIN / "groundstation"), "drill", MISSION, "--out", str(run),
                        "--updates", "6", "--speedup", "5",
                        "--no-team-optimal", "--attack", "jam", "--attack-start", "3",
                        "--attack-duration", "2"], check=True, cwd=ROOT)
        shutil.rmtree(HERE, ignore_errors=True)
        (HERE / "uav").mkdir(parents=True)
        doc = json.loads((run / "results.json").read_text())
        doc["mission_file"] = MISSION  # relative to the repository root
        (HERE / "results.json").write_text(json.dumps(doc, indent=1) + "\n")
        shutil.copy(run / "drill.mcap", HERE / "drill.mcap")
        for tlog in sorted((run / "uav").glob("*.tlog")):
            shutil.copy(tlog, HERE / "uav" / tlog.name)
        expected = essentials(analyse(HERE, Path(tmp) / "analysis"))
    (HERE / "expected_analysis.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(f"wrote {HERE} ({sum(p.stat().st_size for p in HERE.rglob('*') if p.is_file())} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
