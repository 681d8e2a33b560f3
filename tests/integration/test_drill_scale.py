"""A 25 + 25 drill with method = "auto": real processes on loopback, every update played."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tomllib
from pathlib import Path

import pytest
from proc_helpers import console_script, processes_with

#: Drills run one at a time (one xdist worker): each is five processes on a 2-core machine.
pytestmark = [pytest.mark.integration, pytest.mark.drill, pytest.mark.xdist_group("drills")]

ROOT = Path(__file__).resolve().parents[2]
SWARM = ROOT / "missions" / "swarm_25.toml"
UPDATES = 4
#: Slots of 1 wall s (slot_s 2 at speedup 2): a busy 2-core host keeps a 25 + 25 plan,
#: ~0.2-0.7 s there, inside its slot.
SPEEDUP = "2"


@pytest.fixture
def drill(tmp_path: Path):
    """Start the drill; stop its group and every child it left, also when the test fails."""
    out = tmp_path / "swarm"
    proc = subprocess.Popen(
        [console_script("groundstation"), "drill", str(SWARM), "--out", str(out), "--updates",
         str(UPDATES), "--speedup", SPEEDUP, "--no-team-optimal"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, text=True)
    yield proc, out
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    try:
        children = json.loads((out / "processes.json").read_text())
    except (OSError, ValueError):
        children = []
    for c in children:
        if c.get("pid"):
            try:
                os.killpg(c["pid"], signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    proc.stdout.close()


def test_swarm_25_drill_plays_every_update_with_both_teams(drill) -> None:
    proc, out = drill
    text, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, text
    mission = tomllib.loads(SWARM.read_text())
    teams = {t["name"]: t for t in mission["teams"]}
    assert mission["game"]["method"] == "auto"
    assert sum(len(t["positions"]) for t in teams.values()) == 50  # auto: first-order (> 24)
    for name, t in teams.items():
        recs = [json.loads(s) for s in (out / name / f"plan_{name}.jsonl").read_text().splitlines()]
        # the team plays slot k - 1 when (k - 1 - offset) is a multiple of its period
        due = [k for k in range(1, UPDATES + 1) if (k - 1 - t["offset"]) % t["period"] == 0]
        assert [r["k"] for r in recs] == due, recs
        for r in recs:
            # a setpoint for every vehicle but those lost (telemetry 3 wall s old: a stall)
            assert r["setpoints"] and len(r["setpoints"]) + len(r["lost"]) == len(t["positions"])
            assert r["sdp_alpha"] is None, r  # the first-order planner has no SDP alpha
            assert r["lambda2_expected"] >= r["lambda2_before"], r
    doc = json.loads((out / "results.json").read_text())
    assert [u["k"] for u in doc["updates"]] == list(range(1, UPDATES + 1))
    assert all(u["status"] != "no plan received" for u in doc["updates"]), doc["updates"]
    assert doc["failures"] == [], doc["failures"]
    assert doc["final_lambda2"] > doc["initial_lambda2"], doc["lambda2_truth"]
    assert processes_with(str(out), exclude=("pytest", "groundstation drill")) == []
