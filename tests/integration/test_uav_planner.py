"""`groundstation plan --team uav` against `sim-vehicles uav`, both real processes on loopback:
a wrong signing key, a signed pymavlink flight, an unsigned MAVSDK flight (no UGV team runs)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink import mavutil

from groundstation.drill.ready import ClockBeacon, ReadyBoard, fix_t0
from groundstation.drill.supervise import free_tcp_port
from groundstation.drill.supervise import free_udp_ports as free_udp_base
from groundstation.mission import load_mission
from groundstation.protocol import keys
from groundstation.protocol import mavlink_codec as mc
from groundstation.transport.mavlink_link import UdpLink
from groundstation.transport.mavlink_telemetry import TelemetryAssembler
from groundstation.transport.zenoh_link import open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]  # a flight is ~15 s

BIN = Path(sys.executable).parent
CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
MISSION = load_mission(CASE_STUDY)
UAVS = MISSION.team("uav").vehicle_ids
SPEEDUP = 5.0
UPDATES = 3  # the UAV team plays updates 1 and 3 (period 2, offset 0)
KEY_1, KEY_2 = bytes(range(32)), bytes(range(100, 132))
#: Wall seconds the children get to be ready, and the planner to fly its updates (generous:
#: a busy 2-core host; the flight itself is 3 updates of 0.4 s after mission time 0).
READY_S = 60.0
FLIGHT_S = 60.0
#: UAV planner and UAV simulator, as the drill names their ready tokens.
PLANNER_READY, SIM_READY = keys.ready_key("uav-planner", "uav"), keys.ready_key("uav-sim", "uav")


def key_file(tmp_path: Path, key: bytes, name: str) -> Path:
    path = tmp_path / name
    path.write_text(key.hex() + "\n")
    return path


class Planner:
    """A `groundstation plan` process; stdout lines are collected with their arrival time."""

    def __init__(self, argv: list[str], err: Path) -> None:
        self.err_path = err
        with err.open("wb") as fe:
            self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=fe, text=True,
                                         start_new_session=True)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line))

    def output(self) -> str:
        """Its stdout so far, then its stderr (diagnostics: PROBLEM lines)."""
        return "".join(line for _, line in self.lines) + self.err_path.read_text(errors="replace")

    def wait_for(self, text: str, timeout_s: float) -> float:
        """Monotonic time of the first stdout line containing ``text``, or of the poll that
        found it in stderr (diagnostics such as PROBLEM lines are logged there)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, line in list(self.lines):
                if text in line:
                    return t
            if text in self.err_path.read_text(errors="replace"):
                return time.monotonic()
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} within {timeout_s} s:\n{self.output()}\n"
                             f"{self.err_path.read_text(errors='replace')[-3000:]}")

    def wait(self, timeout_s: float = 30.0) -> int:
        code = self.proc.wait(timeout_s)
        self._reader.join(5)
        return code

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(10)
        self._reader.join(5)
        self.proc.stdout.close()


class DrillSide:
    """The test in the drill's place: a Zenoh session the planner and the simulator connect to
    (``hub``), the ready tokens they declare, and the clock it fixes once they are ready."""

    def __init__(self) -> None:
        self.hub = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = open_session([self.hub], None)
        self.board = ReadyBoard(self.session)
        self.beacon: ClockBeacon | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def wait_ready(self, key: str, timeout_s: float = READY_S) -> None:
        deadline = time.monotonic() + timeout_s
        while self.board.seen_at(key) is None:
            assert time.monotonic() < deadline, f"{key} never declared within {timeout_s} s"
            time.sleep(0.05)

    def start_clock(self) -> float:
        """Fix mission time 0 the drill's margin ahead and publish it until :meth:`close`."""
        t0 = fix_t0(time.time(), time.time(), None)
        self.beacon = ClockBeacon(self.session, t0, SPEEDUP)
        beacon = self.beacon

        def repeat() -> None:
            while not self._stop.is_set():
                beacon.tick()
                self._stop.wait(0.1)

        self._thread = threading.Thread(target=repeat, daemon=True)
        self._thread.start()
        return t0

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        if self.beacon is not None:
            self.beacon.close()
        self.board.close()
        self.session.close()


@pytest.fixture
def drill_side():
    d = DrillSide()
    yield d
    d.close()


@pytest.fixture
def start_planner(tmp_path):
    """Factory: ``start_planner(base, hub, out, *flags)`` -> :class:`Planner` writing to
    ``out``, on the clock of the drill at ``hub``; every planner is killed with its process
    group on teardown."""
    started: list[Planner] = []

    def start(base: int, hub: str, out: Path, *flags: str) -> Planner:
        argv = [str(BIN / "groundstation"), "plan", str(CASE_STUDY), "--team", "uav",
                "--updates", str(UPDATES), "--speedup", str(SPEEDUP), "--t0-from-drill",
                "--zenoh-connect", hub, "--mavlink-gcs", f"udpin://127.0.0.1:{base}",
                "--out", str(out), *flags]
        p = Planner(argv, tmp_path / f"planner{len(started)}.stderr")
        started.append(p)
        return p

    yield start
    for p in started:
        p.kill()


@dataclass
class Flight:
    """One planner run against one simulator: both processes, the ports, the --out folder."""

    planner: Planner
    sim: object
    base: int
    out: Path


def fly(tmp_path: Path, start_sim, start_planner, drill_side: DrillSide,
        planner_flags: list[str], sim_flags: list[str], *, planner_ready: bool = True) -> Flight:
    """Start planner and simulator on fresh ports, fix mission time 0 once both are ready
    (as the drill does), and wait for the planner to finish its updates, on time.

    ``planner_ready=False``: a planner that never hears its vehicles (a wrong key) is taken
    as ready once its solver is compiled and it has said what is wrong with every UAV."""
    base = free_udp_base(len(UAVS))
    out = tmp_path / "plan"
    planner = start_planner(base, drill_side.hub, out, *planner_flags)
    sim = start_sim("uav", CASE_STUDY, "--gcs", f"udpout://127.0.0.1:{base}", "--speedup",
                    str(SPEEDUP), "--t0-from-drill", "--zenoh-connect", drill_side.hub,
                    *sim_flags)
    drill_side.wait_ready(SIM_READY)
    if planner_ready:
        drill_side.wait_ready(PLANNER_READY)
    else:
        planner.wait_for("uav planner: solver compiled", READY_S)
        for v in UAVS:
            planner.wait_for(f"PROBLEM: {v}: ", READY_S)
    drill_side.start_clock()
    code = planner.wait(FLIGHT_S)
    assert code == 0, planner.output()
    assert "mission clock from the drill" in planner.output(), planner.output()
    assert "joining the game" not in planner.output(), planner.output()  # it was on time
    return Flight(planner, sim, base, out)


def exit_counters(sim) -> dict[str, dict[str, int]]:
    """SIGTERM the simulator; its per-UAV exit counters ``{uav: {name: value}}``."""
    assert sim.terminate() == 0, sim.stderr()
    out = sim.proc.stdout.read().decode(errors="replace")
    counters = {}
    for line in out.splitlines():
        words = line.split()
        if line.startswith("sim-vehicles uav: uav") and "accepted=" in line:
            counters[words[2]] = {k: int(v) for k, v in (w.split("=") for w in words[3:])
                                  if v.lstrip("-").isdigit()}
    assert sorted(counters) == sorted(UAVS), out
    return counters


def plan_records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "plan_uav.jsonl").read_text().splitlines()]


def holding(state) -> bool:
    """Armed and in HOLD: offboard lost (COM_OF_LOSS_T) after the planner's last setpoint."""
    return state.armed and state.mode == "hold"


def listen_to_team(base: int, key: bytes | None, until=lambda state: True,
                   timeout_s: float = 30.0) -> TelemetryAssembler:
    """Take the planner's place on its ports (it has exited) and fold what the UAVs say
    until every one has reported a position and a heartbeat and its state passes ``until``
    (the test fails after ``timeout_s``)."""
    asm = TelemetryAssembler(UAVS, MISSION.vehicle_ids)
    links = [UdpLink(f"udpin://127.0.0.1:{base + k}") for k in range(len(UAVS))]
    codecs = [mc.MavlinkCodec(255, 190, key=key) for _ in links]
    deadline = time.monotonic() + timeout_s

    def done(v: str) -> bool:
        s = asm.state(v)
        return s.position_enu_m is not None and bool(s.heartbeats) and until(s)

    try:
        while not all(done(v) for v in UAVS):
            assert time.monotonic() < deadline, {v: (asm.state(v).mode, asm.state(v).armed)
                                                 for v in UAVS}
            for link, codec in zip(links, codecs, strict=True):
                for datagram in link.receive():
                    for r in codec.parse(datagram):
                        asm.feed(r)
            time.sleep(0.02)
    finally:
        for link in links:
            link.close()
    return asm


def assert_flew_to_the_plan(records: list[dict], final: dict[str, tuple], tolerance_m: float):
    """The UAV team played updates 1 and 3 and each UAV ended near its last setpoint, far
    (for the team) from where it started."""
    assert [r["k"] for r in records] == [1, 3], records
    # "shrunk": a step accepted after halving (where plan 3 starts depends on how far the
    # UAVs got with plan 1, which a loaded host delays)
    assert all(r["status"] in ("moved", "shrunk") and r["lost"] == [] for r in records), [
        (r["k"], r["status"], r["reason"], r["lost"]) for r in records]
    # each plan raises the team's model of lambda_2 (whether the UAVs reached the first plan
    # before the second depends on the host's load: the end positions below are what counts)
    assert records[0]["lambda2_expected"] > records[0]["lambda2_before"], records
    assert all(r["lambda2_expected"] >= r["lambda2_before"] - 1e-9 for r in records), records
    start = dict(zip(UAVS, MISSION.team("uav").positions_enu_m, strict=True))
    last = records[-1]["setpoints"]
    assert sorted(last) == sorted(UAVS)
    travelled = 0.0
    for v in UAVS:
        assert math.dist(final[v], last[v]) < tolerance_m, (v, final[v], last[v])
        travelled += math.dist(final[v], start[v])
    assert travelled > 2.0, final


def test_wrong_signing_key_is_reported_and_nothing_moves(tmp_path, start_sim, start_planner,
                                                        drill_side):
    f = fly(tmp_path, start_sim, start_planner, drill_side,
            ["--signing-key", str(key_file(tmp_path, KEY_2, "k2.key"))],
            ["--signing-key", str(key_file(tmp_path, KEY_1, "k1.key"))], planner_ready=False)
    out = f.planner.output()
    for v in UAVS:
        assert f"PROBLEM: {v}: telemetry signature does not verify: wrong signing key" in out, out
    records = plan_records(f.out)
    assert [r["k"] for r in records] == [1, 3]
    assert all(r["setpoints"] == {} and sorted(r["lost"]) == sorted(UAVS) for r in records)
    # the planner refused every frame, and sends nothing to an address no verified frame came
    # from: the vehicles see no command of ours (a flood must not steer where replies go)
    assert all(f"uav planner: {v} rx accepted=0 " in out and "rejected_bad_signature=0" not in
               out.split(f"uav planner: {v} rx ")[1].splitlines()[0] for v in UAVS), out
    counters = exit_counters(f.sim)
    assert all(c["setpoints"] == 0 and c["accepted"] == 0 and c["commands"] == 0
               for c in counters.values()), counters


def test_signed_pymavlink_planner_flies_the_team(tmp_path, start_sim, start_planner, drill_side):
    key = key_file(tmp_path, KEY_1, "uav.key")
    f = fly(tmp_path, start_sim, start_planner, drill_side, ["--signing-key", str(key)],
            ["--signing-key", str(key)])
    assert "PROBLEM" not in f.planner.output(), f.planner.output()
    asm = listen_to_team(f.base, KEY_1, until=holding)  # COM_OF_LOSS_T after the last setpoint
    assert_flew_to_the_plan(plan_records(f.out),
                            {v: asm.state(v).position_enu_m for v in UAVS}, 0.3)
    assert all(asm.state(v).armed and asm.state(v).mode == "hold" for v in UAVS)
    counters = exit_counters(f.sim)
    for c in counters.values():  # signed setpoints obeyed in offboard, then the failsafe
        assert c["setpoints"] > 0 and c["rejected_bad_signature"] == 0 and c["failsafes"] >= 1
    # the tlog has both directions: telemetry that moved, setpoints, mission-time rates
    log = mavutil.mavlink_connection(str(f.out / "uav1.tlog"), dialect="common")
    positions, setpoints, rates = [], 0, set()
    while (m := log.recv_match()) is not None:
        if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
            positions.append(mc.enu_from_local_position_ned(m))
        elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.get_srcSystem() == 255:
            setpoints += 1
        elif m.get_type() == "COMMAND_LONG" and m.command == mc.C.MAV_CMD_SET_MESSAGE_INTERVAL:
            rates.add((int(m.param1), round(m.param2)))
    assert setpoints > 10 and math.dist(positions[0], positions[-1]) > 0.5, positions[::20]
    assert (mc.C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000) in rates  # 10 Hz x speedup 5


def test_mavsdk_planner_flies_the_unsigned_team(tmp_path, start_sim, start_planner, drill_side):
    f = fly(tmp_path, start_sim, start_planner, drill_side, ["--c2", "mavsdk"], ["--no-signing"])
    assert "PROBLEM" not in f.planner.output(), f.planner.output()
    assert "Traceback" not in f.planner.err_path.read_text(errors="replace")
    # the planner closed MAVSDK: its 20 Hz setpoints stop, offboard -> hold
    asm = listen_to_team(f.base, None, until=holding)
    assert_flew_to_the_plan(plan_records(f.out),
                            {v: asm.state(v).position_enu_m for v in UAVS}, 0.3)
    assert all(asm.state(v).armed and asm.state(v).mode == "hold" for v in UAVS)
    counters = exit_counters(f.sim)
    for c in counters.values():  # armed, offboard entered (failsafe on loss), setpoints
        assert c["setpoints"] > 0 and c["commands"] > 0 and c["failsafes"] >= 1, counters
