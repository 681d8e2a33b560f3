"""`groundstation analyze` on a checked-in drill run folder gives the checked-in analysis.

The folder (tests/data/drill_run: results.json, drill.mcap, the six UAV tlogs) was written
by the project's own simulators and planners in a short drill with a jammed link; the
expected analysis was made from it by tests/data/regenerate_drill_run.py. A change of the
readers or of the analysis that changes what an operator is told fails here.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "data"))
from regenerate_drill_run import HERE, MISSION, essentials  # noqa: E402


def _close(a, b, path="") -> list[str]:
    """Differences between two JSON documents, numbers to 1e-6 relative."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in _close(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items, expected {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _close(x, y, f"{path}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        # no solver, no iteration: fixed logs through eigh and sums differ by <= 2e-15
        # across BLAS kernels (OPENBLAS_CORETYPE Nehalem, Haswell); 1e-6 only absorbs that
        if a is None or b is None or a != pytest.approx(b, rel=1e-6, abs=1e-9):
            return [f"{path}: {a} != {b}"]
        return []
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def test_the_checked_in_run_folder_gives_the_checked_in_analysis(tmp_path):
    expected = json.loads((HERE / "expected_analysis.json").read_text())
    done = subprocess.run([str(Path(sys.executable).parent / "groundstation"), "analyze",
                           str(HERE), "--mission", MISSION, "--out", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    got = essentials(json.loads((tmp_path / "analysis.json").read_text()))
    diffs = _close(got, expected)
    assert diffs == [], diffs[:20]
    # and the story it tells: the drill's jammed link is among the events
    jam = next(a for a in json.loads((HERE / "results.json").read_text())["attacks"])
    kinds = {(e["kind"], tuple(sorted(e["vehicles"]))) for e in got["events"]}
    assert ("adversary", tuple(sorted(jam["target"]))) in kinds
