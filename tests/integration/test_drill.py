"""The drill as operators run it: real processes on loopback, faults, no orphans."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from proc_helpers import processes_with

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"
BIN = Path(sys.executable).parent
SPEEDUP = "10"  # the default; tests that need slower clocks pass --speedup


def drill_argv(out: Path, updates: int, *extra: str) -> list[str]:
    return [str(BIN / "groundstation"), "drill", str(CASE), "--out", str(out), "--updates",
            str(updates), "--speedup", SPEEDUP, "--warmup", "10", "--no-team-optimal", *extra]


def descendants_alive(out: Path) -> list[str]:
    """Processes whose command line names this drill's output folder (its children)."""
    return processes_with(str(out), exclude=("pytest", "groundstation drill"))


class Drill:
    """A drill process started by a test; always stopped with its group."""

    def __init__(self, out: Path, updates: int, *extra: str) -> None:
        self.out = out
        self.proc = subprocess.Popen(drill_argv(out, updates, *extra), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for_update(self, k: int, timeout: float = 90) -> None:
        """Block until the drill has sampled update ``k``."""
        deadline = time.monotonic() + timeout
        mark = f"update {k:>3}:"
        while not any(line.startswith(mark) for line in self.lines):
            assert self.proc.poll() is None, "".join(self.lines)
            assert time.monotonic() < deadline, "".join(self.lines)
            time.sleep(0.05)

    def children(self) -> dict[str, dict]:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                procs = json.loads((self.out / "processes.json").read_text())
                if all(p.get("pid") for p in procs):
                    return {p["name"]: p for p in procs}
            except (OSError, ValueError):
                pass
            time.sleep(0.2)
        raise AssertionError("drill never wrote processes.json")

    def wait(self, timeout: float = 180) -> tuple[int, str]:
        self.proc.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return self.proc.returncode, "".join(self.lines)

    def results(self) -> dict:
        return json.loads((self.out / "results.json").read_text())

    def kill(self) -> None:
        """Stop the drill (SIGTERM lets it stop its children), then anything left of it."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        if descendants_alive(self.out):
            subprocess.run(["pkill", "-9", "-f", str(self.out)], check=False)


@pytest.fixture
def drill(tmp_path):
    started: list[Drill] = []

    def start(updates: int, *extra: str, name: str = "drill") -> Drill:
        d = Drill(tmp_path / name, updates, *extra)
        started.append(d)
        return d

    yield start
    for d in started:
        d.kill()




def test_short_drill_writes_results_tlogs_and_mcap(drill):
    d = drill(6, "--speedup", "5")
    code, out = d.wait()
    assert code == 0, out
    assert descendants_alive(d.out) == []
    doc = json.loads((d.out / "results.json").read_text())
    assert [u["k"] for u in doc["updates"]] == [1, 2, 3, 4, 5, 6]
    assert len(doc["lambda2_truth"]) == 6 and len(doc["lambda2_believed"]) == 6
    assert doc["lambda2_truth"][-1] > 3 * doc["initial_lambda2"]
    # truth and belief agree within GNSS noise and motion
    assert doc["lambda2_believed"][-1] == pytest.approx(doc["lambda2_truth"][-1], rel=0.1)
    assert all(u["status"] in ("moved", "shrunk") for u in doc["updates"]), doc["updates"]
    assert doc["failures"] == []
    for k in range(1, 7):
        assert (d.out / "uav" / f"uav{k}.tlog").stat().st_size > 0
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(d.out / "uav" / "uav1.tlog"))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= types
    from mcap.reader import make_reader

    with open(d.out / "drill.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert any(t.startswith("swarm/ugv/") for t in topics)
    assert any(t.startswith("picture/uav/") for t in topics)
    assert any(t.startswith("sim/truth/") for t in topics)
    for name in ("uav-sim", "ugv-sim", "uav-planner", "ugv-planner"):
        assert (d.out / "logs" / f"{name}.log").exists()
    assert (d.out / "fig2b_lambda2.png").exists() and (d.out / "truth_vs_belief.png").exists()


def kill_group(pid: int) -> None:
    os.killpg(pid, signal.SIGKILL)


def test_ugv_simulator_killed_mid_drill(drill):
    d = drill(10, "--speedup", "2")  # slow enough for the 3 s telemetry timeout to show
    d.wait_for_update(4)
    kill_group(d.children()["ugv-sim"]["pid"])
    code, out = d.wait()
    assert code == 1, out
    assert "FAILURE: ugv-sim exited" in out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert [u["k"] for u in doc["updates"]] == list(range(1, 11))  # the drill played on
    assert any("ugv-sim exited" in f for f in doc["failures"])
    ugv_log = (d.out / "logs" / "ugv-planner.log").read_text()
    assert "lost: ugv1, ugv2, ugv3, ugv4, ugv5, ugv6" in ugv_log
    uav_plans = [json.loads(x) for x in (d.out / "uav" / "plan_uav.jsonl").read_text().splitlines()]
    assert uav_plans[-1]["k"] == 9  # the UAV planner played its last slot, UGVs removed
    assert doc["updates"][-1]["lambda2_truth"] > 0  # the UAVs alone stay connected


def test_planner_killed_and_restarted(drill):
    reference = drill(20, "--speedup", "4", name="uninterrupted")
    code, out = reference.wait()
    assert code == 0, out
    d = drill(20, "--speedup", "4", name="restarted")
    d.wait_for_update(5)
    kill_group(d.children()["ugv-planner"]["pid"])
    code, out = d.wait()
    assert code == 0, out
    assert "ugv-planner exited with code -9; restarting it" in out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert doc["processes"][[p["name"] for p in doc["processes"]].index("ugv-planner")]["restarts"] == 1
    assert "joining the game at update" in (d.out / "logs" / "ugv-planner.log").read_text()
    assert doc["final_lambda2"] == pytest.approx(reference.results()["final_lambda2"], rel=0.05)


def test_drill_converges_with_20_percent_c2_loss(drill):
    d = drill(20, "--speedup", "5", "--c2-loss", "0.2")
    code, out = d.wait()
    assert code == 0, out
    doc = d.results()
    assert doc["c2_loss"] == 0.2
    assert doc["converged_at"] is not None, doc["lambda2_truth"]
    assert doc["final_lambda2"] > 5.0


def test_ctrl_c_stops_every_child_and_keeps_what_was_played(drill):
    d = drill(20, "--speedup", "5")
    d.wait_for_update(3)
    os.kill(d.proc.pid, signal.SIGINT)
    code, out = d.wait(timeout=60)
    assert code == 130, out
    assert descendants_alive(d.out) == []
    doc = d.results()
    assert doc["interrupted"] is True
    assert 3 <= len(doc["updates"]) < 20
