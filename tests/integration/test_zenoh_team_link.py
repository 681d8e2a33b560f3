"""ZenohTeamLink against a real ``sim-vehicles ugv`` process over loopback Zenoh."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from contextlib import contextmanager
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


@contextmanager
def ugv_link(start_sim, zenoh_client, *flags: str):
    """A real ``sim-vehicles ugv`` of the case study (speedup 5, ``flags``), a session to it
    and a started ZenohTeamLink of its team: ``(sim, session, link)``; the link closed after."""
    sim = start_sim("ugv", CASE_STUDY, "--speedup", "5", *flags)
    session = zenoh_client(sim.locators)
    link = ZenohTeamLink(session, "ugv", UGV.vehicle_ids)
    link.start()
    try:
        yield sim, session, link
    finally:
        link.close()

def test_setpoints_and_engage_drive_a_ugv_then_sim_death_is_a_problem(start_sim, zenoh_client):
    with ugv_link(start_sim, zenoh_client) as (sim, _, link):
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
            def engaged():  # engaged again until a setpoint has landed and offboard holds
                link.engage("ugv1")
                t = link.tracks()["ugv1"]
                return t.armed and t.mode == "offboard"

            wait_until(engaged, 30, "ugv1 armed and offboard")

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
    link.close()  # safe twice (ugv_link closed it)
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


def test_the_zenoh_kind_is_built_from_the_spec_and_stamps_its_mission_time():
    from groundstation.protocol import keys
    from groundstation.protocol.payload import decode
    from groundstation.protocol.swarm import Setpoint
    from groundstation.transport.c2 import C2Spec, GeoOrigin, open_team_link
    from groundstation.transport.zenoh_link import open_session

    session = open_session()
    got: list[Setpoint] = []
    sub = session.declare_subscriber(keys.setpoint_key("ugv", "ugv2"),
                                     lambda s: got.append(decode(Setpoint, s.payload.to_bytes())))
    try:
        spec = C2Spec(team="ugv", transport="zenoh", vehicle_ids=("ugv1", "ugv2"),
                      mission_vehicle_ids=("uav1", "ugv1", "ugv2"),
                      origin=GeoOrigin(47.4, 8.5, 488.0), clock=lambda: 7.0,
                      mission_now_s=lambda: 42.5)
        link = open_team_link("zenoh", spec, session=session)
        assert isinstance(link, ZenohTeamLink) and link.vehicles == ("ugv1", "ugv2")
        with link:
            wait_until(lambda: link.send_setpoint("ugv2", (1.0, 2.0, 0.0)) or got, 5, "a setpoint")
        assert got[0].position_enu_m == (1.0, 2.0, 0.0) and got[0].t_s == 42.5  # mission time
    finally:
        sub.undeclare()
        session.close()


def test_a_ugv_estimator_report_rides_its_track_as_a_uavs_estimator_status_does(start_sim,
                                                                                zenoh_client):
    """With --estimator each UGV reports what its estimator says of its fix on
    swarm/ugv/<id>/estimator; the planner's link carries it on the vehicle's track (the extra
    ``gps_glitch`` and ``pos_horiz_ratio`` a UAV's ESTIMATOR_STATUS gives), and a counterfeit
    the receiver flags raises the glitch of its victim alone."""
    from groundstation.protocol.payload import encode
    from groundstation.protocol.sim import GnssSpoof

    with ugv_link(start_sim, zenoh_client, "--estimator") as (_, session, link):
        tracks = wait_until(lambda: len(link.tracks()) == 6 and all(
            "gps_glitch" in t.extra for t in link.tracks().values()) and link.tracks(), 10,
            "6 tracks with their estimator's word")
        assert all(t.extra["gps_glitch"] == 0.0 and t.extra["pos_horiz_ratio"] >= 0.0
                   for t in tracks.values()), {v: t.extra for v, t in tracks.items()}
        session.put("sim/gnss/ugv3", encode(GnssSpoof("ugv3", "spoofer", -100.0, (20.0, -5.0, 0.0))))
        flagged = wait_until(lambda: link.tracks()["ugv3"].extra["gps_glitch"] == 1.0
                             and link.tracks(), 10, "ugv3's glitch")
        assert all(t.extra["gps_glitch"] == 0.0 for v, t in flagged.items() if v != "ugv3")
        assert link.refusals == {}


def test_a_ugv_without_an_estimator_says_nothing_of_its_fix(start_sim, zenoh_client):
    with ugv_link(start_sim, zenoh_client) as (_, _, link):
        tracks = wait_until(lambda: len(link.tracks()) == 6 and link.tracks(), 10, "6 tracks")
        time.sleep(1.0)  # 2 estimator periods at speedup 5, had there been an estimator
        assert not any("gps_glitch" in t.extra for t in link.tracks().values()), tracks
