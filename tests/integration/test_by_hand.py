"""A drill started by hand, as docs/field_drill.md shows it for one machine: no supervisor.

Four OS processes (both simulators, both planners), each in its own process group,
with the doc's flags; the UAV simulator listens for Zenoh and the others connect to
it; an observer session in the test records ``picture/**`` (MCAP) and scores truth
against belief as ``groundstation drill`` would.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import time
from pathlib import Path

import pytest
from drill_oracle import case_study
from proc_helpers import console_script, processes_with

from groundstation.drill.supervise import free_tcp_port, free_udp_ports

pytestmark = [pytest.mark.integration, pytest.mark.drill, pytest.mark.timeout(60),
              pytest.mark.xdist_group("drills")]

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "missions" / "paper_case_study.toml"
SPEEDUP = 5.0
UPDATES = 6
SLOT_S = 2.0  # game.slot_s of the case study
#: Wall s from the first start to mission time 0 (with 8 s a planner joined late in a
#: fresh-clone run while the other worker was busy).
LEAD_S = 14.0
#: README, benchmarks: five drills ended within -3.2% .. +0.6% of simulate's 5.699, how
#: far timing alone (the picture lagging the robots that still move) moves one drill.
DRILL_SPREAD = 0.032
QUALITY_NOISE = 0.02  # the simulators' default radio.quality_noise (the mission sets none)


def alive_with(marker: str) -> list[str]:
    """Command lines of running processes that contain ``marker`` (our --t0-wall)."""
    return processes_with(marker)


class Started:
    """The processes a test started; each in its own session, killed with its group."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        self.logs.mkdir(parents=True, exist_ok=True)
        with open(self.logs / f"{name}.log", "wb") as out:
            proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True, cwd=ROOT)
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def all_logs(self) -> str:
        return "\n".join(f"--- {n}\n{self.log(n)}" for n in self.procs)

    def wait_line(self, name: str, prefix: str, timeout_s: float = 15.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.log(name).splitlines():
                if line.startswith(prefix):
                    return line
            assert self.procs[name].poll() is None, self.all_logs()
            time.sleep(0.05)
        raise AssertionError(f"{name} never printed {prefix!r}\n{self.all_logs()}")

    def interrupt(self, name: str, timeout_s: float = 10.0) -> int:
        """Ctrl-C, as an operator stops it in its terminal; the exit code."""
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        return proc.wait(timeout_s)

    def kill_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for proc in self.procs.values():
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
            try:  # the group may outlive its leader
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def started(tmp_path):
    s = Started(tmp_path / "logs")
    yield s
    s.kill_all()


def by_hand_commands(key: Path, out: Path, zenoh_port: int, mavlink_base: int,
                     t0: str) -> dict[str, list[str]]:
    """docs/field_drill.md, "One machine", with free ports instead of 7447 and 14540."""
    hub = f"tcp/127.0.0.1:{zenoh_port}"
    clock = ["--speedup", str(SPEEDUP), "--t0-wall", t0]
    sim, gs = console_script("sim-vehicles"), console_script("groundstation")
    return {
        "uav-sim": [sim, "uav", str(CASE), "--signing-key", str(key),
                    "--gcs", f"udpout://127.0.0.1:{mavlink_base}", "--zenoh-listen", hub, *clock],
        "ugv-sim": [sim, "ugv", str(CASE), "--zenoh-connect", hub, *clock],
        "uav-planner": [gs, "plan", str(CASE), "--team", "uav",
                        "--mavlink-gcs", f"udpin://127.0.0.1:{mavlink_base}", "--signing-key",
                        str(key), "--out", str(out / "uav"), "--updates", str(UPDATES),
                        "--zenoh-connect", hub, *clock],
        "ugv-planner": [gs, "plan", str(CASE), "--team", "ugv", "--out",
                        str(out / "ugv"), "--updates", str(UPDATES), "--zenoh-connect", hub, *clock],
    }


def plans(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_drill_started_by_hand_on_one_machine(started, tmp_path):
    from mcap.reader import make_reader

    from groundstation.drill.score import Scoreboard
    from groundstation.mission import load_mission
    from groundstation.protocol import keys, picture
    from groundstation.protocol.clock import MissionClock
    from groundstation.recording import McapRecorder
    from groundstation.transport.zenoh_link import open_session, subscribe

    mission = load_mission(CASE)
    facts = case_study(CASE)  # the oracle: the file itself and the paper's lambda_2
    key = tmp_path / "uav.key"
    key.write_text(secrets.token_hex(32) + "\n")  # the doc's key command
    key.chmod(0o600)
    out = tmp_path / "runs"
    port, base = free_tcp_port(), free_udp_ports(6)
    t0 = repr(time.time() + LEAD_S)  # as `python3 -c 'import time; print(time.time()+8)'` prints
    cmds = by_hand_commands(key, out, port, base, t0)
    clock = MissionClock(SPEEDUP, float(t0))

    started.start("uav-sim", cmds["uav-sim"])
    started.wait_line("uav-sim", f"zenoh listening on tcp/127.0.0.1:{port}")
    observer = open_session(None, [f"tcp/127.0.0.1:{port}"])
    board = Scoreboard(mission)
    tracks: dict[str, set[str]] = {}  # vehicle -> teams that published a track of it
    plans_seen: set[tuple[str, int]] = set()

    def on_picture(key_expr: str, payload: bytes) -> None:
        msg = picture.decode_picture(payload)
        if isinstance(msg, picture.PictureTrack):
            tracks.setdefault(msg.vehicle_id, set()).add(msg.team)
        else:
            plans_seen.add((msg.team, msg.k))

    subs = [subscribe(observer, "picture/**", on_picture),
            subscribe(observer, "picture/**", board.picture.on_sample),
            subscribe(observer, "sim/truth/*", board.on_truth)]
    recorder = McapRecorder(tmp_path / "observer.mcap", observer, key_exprs=("picture/**",))
    try:
        for name in ("ugv-sim", "uav-planner", "ugv-planner"):
            started.start(name, cmds[name])
        planners = {n: started.procs[n] for n in ("uav-planner", "ugv-planner")}
        exited_at: dict[str, float] = {}
        clock.sleep_until(UPDATES * SLOT_S - 0.02 * SLOT_S)  # end of the last update
        x, gone = board.truth_state()
        believed = board.lambda2_believed()
        deadline = time.monotonic() + 10.0
        while len(exited_at) < 2 and time.monotonic() < deadline:
            for name, proc in planners.items():
                if name not in exited_at and proc.poll() is not None:
                    exited_at[name] = time.time()
            time.sleep(0.02)
    finally:
        recorder.close()
        for s in subs:
            s.undeclare()
        observer.close()
    logs = started.all_logs()
    assert sorted(exited_at) == ["uav-planner", "ugv-planner"], logs
    for name, proc in planners.items():
        assert proc.returncode == 0, logs
        # a planner waits for the end of the last update before it exits
        assert exited_at[name] >= clock.wall_at(UPDATES * SLOT_S) - 0.05, logs
        assert "joining the game" not in started.log(name), logs  # it was up before t0
    # the simulators run until stopped: Ctrl-C, as in their terminals
    assert started.interrupt("ugv-sim") == 0, logs
    assert started.interrupt("uav-sim") == 0, logs
    assert alive_with(t0) == []

    uav, ugv = plans(out / "uav" / "plan_uav.jsonl"), plans(out / "ugv" / "plan_ugv.jsonl")
    assert [p["k"] for p in uav] == [1, 3, 5], logs
    assert [p["k"] for p in ugv] == [2, 4, 6], logs
    merged = sorted(uav + ugv, key=lambda p: p["k"])
    for p in merged:
        assert p["status"] in ("moved", "shrunk"), p
        assert p["lost"] == [] and p["stale"] == [], p  # own telemetry and the other's picture
        assert len(p["setpoints"]) == 6, p
    expected = [p["lambda2_expected"] for p in merged]
    assert all(b > a for a, b in zip(expected[:-1], expected[1:], strict=True)), expected
    assert expected[-1] > 5 * merged[0]["lambda2_before"], expected
    for k in range(1, 7):
        assert (out / "uav" / f"uav{k}.tlog").stat().st_size > 0

    # the observer's picture: tracks of all 12 vehicles, each from its own team, every plan
    assert sorted(tracks) == sorted(mission.vehicle_ids), tracks
    assert all(teams == {v[:3]} for v, teams in tracks.items()), tracks
    assert plans_seen == {(p["team"], p["k"]) for p in merged}
    with open(tmp_path / "observer.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {keys.track_key(v[:3], v) for v in mission.vehicle_ids} <= topics
    assert {"picture/uav/plan", "picture/ugv/plan"} <= topics
    # truth (sim/**) and belief (picture/**) at the end of the game agree, and grew
    assert gone == []
    truth, lam0 = facts.lambda2(x), facts.lambda2(facts.positions_enu_m)
    assert truth > 3 * lam0, (lam0, truth)
    # the belief is one draw of the GNSS noise (relative sd: the noise floor the drill
    # would report at this configuration): 3 of them, plus the documented drill spread
    floor = facts.noise_floor(x)
    assert 0.0 < floor < 0.05, floor
    # and the radios measure link quality with noise (radio.quality_noise, 0.02): a link
    # weaker than 3 sigma may go unheard by both ends, and the planners then count it as cut
    tol = 3 * floor + DRILL_SPREAD
    weak_unheard = facts.lambda2(x, min_weight=3 * QUALITY_NOISE)
    assert min(weak_unheard, truth) * (1 - tol) <= believed <= truth * (1 + tol), (
        truth, weak_unheard, believed, floor)
