"""ZenohTeamLink against a real ``sim-vehicles ugv`` process over loopback Zenoh."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.protocol.payload import PayloadError
from groundstation.transport.zenoh_team import ZenohTeamLink

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
UGV = load_mission(CASE_STUDY).team("ugv")


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def test_setpoints_and_engage_drive_a_ugv_then_sim_death_is_a_problem(start_sim, zenoh_client):
    sim = start_sim("ugv", CASE_STUDY, "--speedup", "5")
    session = zenoh_client(sim.locators)
    link = ZenohTeamLink(session, "ugv", UGV.vehicle_ids)
    link.start()
    try:
        link.start()  # idempotent
        tracks = wait_until(lambda: len(link.tracks()) == 6 and link.tracks(), 10, "6 tracks")
        assert wait_until(lambda: link.alive() == set(UGV.vehicle_ids), 5, "6 tokens")
        assert link.problems() == []
        t1 = tracks["ugv1"]
        assert t1.position_enu_m == pytest.approx(UGV.positions_enu_m[0][:2] + (0.0,), abs=0.1)
        assert not t1.armed and t1.mode == "hold"
        assert t1.received_s <= time.monotonic()
        assert t1.extra["fix_type"] == 6.0 and t1.extra["t_s"] > 0

        target = tuple(np.add(t1.position_enu_m, (2.0, 0.5, 0.0)))
        with pytest.raises(ValueError):
            link.send_setpoint("uav1", target)
        with pytest.raises(PayloadError):
            link.send_setpoint("ugv1", (float("nan"), 0.0, 0.0))
        link.engage("ugv2")  # no setpoint ever sent: the vehicle arms but refuses offboard
        stop = threading.Event()

        def stream() -> None:  # setpoints first (10 Hz wall = 2 Hz at speedup 5)
            while not stop.is_set():
                link.send_setpoint("ugv1", target)
                stop.wait(0.1)

        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        try:
            time.sleep(0.15)

            def engaged():
                link.engage("ugv1")
                t = link.tracks()["ugv1"]
                return t.armed and t.mode == "offboard"

            wait_until(engaged, 5, "ugv1 armed and offboard")

            def arrived_track():
                t = link.tracks()["ugv1"]
                return t if np.linalg.norm(np.subtract(t.position_enu_m, target)) < 0.1 else None

            arrived = wait_until(arrived_track, 15, "arrival")
            # the track keeps coming: a later state is stamped later on the link's clock
            wait_until(lambda: link.tracks()["ugv1"].received_s > arrived.received_s, 5,
                       "a newer track after arrival")
        finally:
            stop.set()
            streamer.join()
        ugv2 = link.tracks()["ugv2"]
        assert ugv2.armed and ugv2.mode == "hold"

        # a malformed state from another session: dropped, counted, never raised
        other = zenoh_client(sim.locators)

        def two_problems():  # repeated: the new session's first puts may precede its routes
            other.put("swarm/ugv/ugv4/state", b"{not json")
            other.put("swarm/ugv/ugv9/state", b"{}")
            return len(link.problems()) == 2

        wait_until(two_problems, 5, "two problems")
        text = "\n".join(link.problems())
        assert re.search(r"ugv4: dropped \d+ malformed state payload\(s\); last: state: "
                         "malformed JSON", text), text
        assert re.search(r"swarm/ugv/ugv9/state: ignored \d+ state\(s\)", text), text
        assert link.tracks()["ugv4"].mode == "hold"  # the good track is kept

        os.killpg(sim.proc.pid, signal.SIGKILL)  # the simulator dies without a word
        wait_until(lambda: "ugv3: liveliness token gone (simulator or vehicle down)"
                   in link.problems(), 15, "liveliness problem")
        assert link.alive() == set()
    finally:
        link.close()
        link.close()  # safe twice
    link.send_setpoint("ugv1", (0.0, 0.0, 0.0))  # after close: counted, not raised
    assert any("link not started or closed" in p for p in link.problems())


def test_liveliness_never_seen_is_reported_after_the_grace_time():
    from groundstation.transport.zenoh_link import open_session

    session = open_session()
    try:
        now = [100.0]
        link = ZenohTeamLink(session, "ugv", ("ugv1",), clock=lambda: now[0],
                             liveliness_grace_s=2.0)
        with link:
            assert link.problems() == []
            now[0] += 2.5
            assert link.problems() == ["ugv1: no liveliness token on swarm/ugv/ugv1 "
                                       "(simulator not running, or not connected?)"]
            token = session.liveliness().declare_token("swarm/ugv/ugv1")
            wait_until(lambda: link.alive() == {"ugv1"}, 5, "token")
            assert link.problems() == []
            token.undeclare()
            wait_until(lambda: link.problems() == [
                "ugv1: liveliness token gone (simulator or vehicle down)"], 5, "token gone")
            token = session.liveliness().declare_token("swarm/ugv/ugv1")
            wait_until(lambda: link.problems() == [
                "ugv1: liveliness token was lost 1 time(s), back now"], 5, "token back")
            token.undeclare()
    finally:
        session.close()
    with pytest.raises(ValueError):
        ZenohTeamLink(session, "ugv/*", ("ugv1",))
