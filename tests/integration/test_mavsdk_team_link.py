"""MavsdkTeamLink in-process against `sim-vehicles uav`: tracks and neighbour tables through
MAVSDK 4, plain problems for a signing team and for UAVs that are not there, a clean close."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from groundstation.drill.supervise import free_udp_ports as free_udp_base
from groundstation.mission import load_mission
from groundstation.transport.c2 import C2Spec, GeoOrigin
from groundstation.transport.mavsdk_team import MavsdkTeamLink

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

CASE_STUDY = Path(__file__).resolve().parents[2] / "missions" / "paper_case_study.toml"
MISSION = load_mission(CASE_STUDY)
UAVS = MISSION.team("uav").vehicle_ids


def until(cond, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"{what} not within {timeout_s} s")


@pytest.fixture
def link_factory():
    links: list[MavsdkTeamLink] = []

    def make(address: str, **kwargs) -> MavsdkTeamLink:
        o = MISSION.origin
        spec = C2Spec(team="uav", transport="mavlink", vehicle_ids=UAVS,
                      mission_vehicle_ids=MISSION.vehicle_ids,
                      origin=GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m), address=address)
        link = MavsdkTeamLink(spec, **kwargs)
        links.append(link)
        link.start()
        return link

    yield make
    for link in links:
        link.close()


def test_signing_team_tracks_neighbours_and_refused_commands(tmp_path, start_sim, link_factory):
    key = tmp_path / "uav.key"
    key.write_text(bytes(range(32)).hex() + "\n")
    base = free_udp_base(len(UAVS))
    sim = start_sim("uav", CASE_STUDY, "--gcs", f"udpout://127.0.0.1:{base}",
                    "--signing-key", str(key))
    link = link_factory(f"udpin://127.0.0.1:{base}")
    tracks = until(lambda: (t := link.tracks()) and len(t) == len(UAVS)
                   and all(tr.neighbours and tr.mode != "other" for tr in t.values()) and t,
                   10, "six tracks with modes and tables")
    start = dict(zip(UAVS, MISSION.team("uav").positions_enu_m, strict=True))
    for v, tr in tracks.items():
        assert tr.position_enu_m == pytest.approx(start[v], abs=0.3)  # ENU from NED
        assert tr.mode == "hold" and not tr.armed
        assert set(tr.neighbours) <= set(MISSION.vehicle_ids) - {v}
        assert all(0 < q <= 1 for q in tr.neighbours.values())
    assert "uav2" in tracks["uav1"].neighbours  # 2.1 m apart: a weak same-team link
    link.send_setpoint("uav1", (0.5, 0.0, 3.0))
    link.engage("uav1")  # handed to the loop: returns before the vehicle could answer
    assert not [p for p in link.problems() if "action.arm" in p]
    line = until(lambda: [p for p in link.problems() if p.startswith("uav1: MAVSDK action.arm")],
                 15, "the refused arm")[0]
    assert "TIMEOUT" in line and "--no-signing" in line
    link.close()
    assert not [th.name for th in threading.enumerate() if th.name.startswith("mavsdk")]
    assert sim.terminate() == 0
    [line] = [x for x in sim.proc.stdout.read().decode().splitlines() if " uav1 accepted=" in x]
    c = {k: v for k, _, v in (w.partition("=") for w in line.split()[3:])}
    assert c["commands"] == "0" and c["setpoints"] == "0" and int(c["rejected_unsigned"]) > 0


def test_uavs_that_are_not_there_are_problems(link_factory):
    base = free_udp_base(len(UAVS))
    link = link_factory(f"udpin://127.0.0.1:{base}", discovery_timeout_s=0.5)
    found = until(lambda: len(link.problems()) == len(UAVS), 5, "six discovery problems")
    assert found and link.tracks() == {}
    assert f"uav3: no MAVLink system 3 heard on udpin://127.0.0.1:{base + 2}" in "\n".join(
        link.problems())
    link.engage("uav1")  # nothing to engage yet: quietly ignored
    link.close()
    link.close()
