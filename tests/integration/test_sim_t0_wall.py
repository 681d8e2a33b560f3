"""``--t0-wall``: both simulators run the same mission clock (Unix time of mission time 0)."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from groundstation.protocol.clock import MissionClock
from groundstation.protocol.payload import decode
from groundstation.protocol.sim import Truth
from groundstation.protocol.swarm import VehicleState
from groundstation.transport.zenoh_link import subscribe
from sim_vehicles.uav import sim as uav

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
SPEEDUP = 2.0


def _first(session, key: str, cls, clock: MissionClock, timeout_s: float = 10.0):
    """The first decoded sample on ``key`` and the local mission time at its receipt."""
    got: list = []
    ready = threading.Event()

    def on_sample(_key: str, payload: bytes) -> None:
        if not ready.is_set():
            got.append((decode(cls, payload), clock.now_s()))
            ready.set()

    sub = subscribe(session, key, on_sample)
    try:
        assert ready.wait(timeout_s), f"nothing on {key}"
    finally:
        sub.undeclare()
    return got[0]


def test_ugv_and_uav_sims_share_one_mission_clock(start_sim, zenoh_client):
    t0 = time.time() - 100.0  # mission time 0 was 100 wall seconds ago
    clock = MissionClock(SPEEDUP, t0)
    flags = ["--speedup", str(SPEEDUP), "--t0-wall", repr(t0)]
    t_start = clock.now_s()  # before either simulator exists: nothing they stamp is earlier
    ugv = start_sim("ugv", CASE_STUDY, *flags)

    os.environ["MAVLINK20"] = "1"
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
    try:
        port = gcs.port.getsockname()[1]
        every_uav = ",".join([f"udpout://127.0.0.1:{port}"] * 6)
        sim_uav = start_sim("uav", CASE_STUDY, "--gcs", every_uav, "--no-signing", *flags)
        session = zenoh_client(ugv.locators + sim_uav.locators)

        # each stamp on the shared clock: after the simulators started, before it arrived (a
        # simulator counting from its own start would stamp a few seconds, not 200)
        state, t_ugv = _first(session, "swarm/ugv/ugv2/state", VehicleState, clock)
        assert t_start <= state.t_s <= t_ugv, (t_start, state.t_s, t_ugv)
        assert t_start > 2 * 100.0
        truth, t_uav = _first(session, "sim/truth/uav3", Truth, clock)
        assert t_start <= truth.t_s <= t_uav, (t_start, truth.t_s, t_uav)

        # queued datagrams may be old (never ahead of the clock); a fresh one must agree
        deadline = time.monotonic() + 5
        while True:
            m = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == 1:
                lag_s = clock.now_s() - m.time_boot_ms / 1000
                assert lag_s > -0.1, "the UAV's clock runs ahead of the shared clock"
                if lag_s < 0.5:
                    break
            assert time.monotonic() < deadline, "no fresh GLOBAL_POSITION_INT from uav1"
    finally:
        gcs.close()


def test_uav_sim_refuses_a_non_finite_t0(capsys):
    # a future t0 is how a drill starts its processes before mission time 0: allowed
    for t0 in ("nan", "-inf"):
        assert uav.main([str(CASE_STUDY), "--no-signing", f"--t0-wall={t0}"]) == 2
        err = capsys.readouterr().err
        assert "--t0-wall" in err and err.count("\n") == 1, err
