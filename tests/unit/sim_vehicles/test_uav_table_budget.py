"""The neighbour-table frame budget (TABLE_FRAMES_PER_MISSION_S): a case-study table keeps its
2 Hz; a swarm's big table waits (n + 1) / budget mission seconds for the next one."""

from __future__ import annotations

import numpy as np

from groundstation.mission import Origin
from groundstation.protocol import mavlink_codec as mc
from groundstation.protocol import mavlink_neighbours as nb
from sim_vehicles.gnss import GnssReceiver
from sim_vehicles.kinematics import KinematicLimits
from sim_vehicles.uav.protocol import TABLE_FRAMES_PER_MISSION_S, UavEndpoint
from sim_vehicles.vehicle import SimVehicle

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def fly(entries: int, seconds: float = 4.0, dt: float = 0.02):
    """Tables and heartbeats a UAV hearing ``entries`` neighbours sends in ``seconds``."""
    ids = ("uav1", *(f"u{i}" for i in range(1, entries + 1)))
    table = {f"u{i}": 0.5 for i in range(1, entries + 1)}
    vehicle = SimVehicle("uav1", "uav", (0.0, 0.0, 3.0), KinematicLimits(2.0, 2.0),
                         GnssReceiver(noise_m=0.0))
    ep = UavEndpoint(vehicle, 1, mc.MavlinkCodec(1, 1), ORIGIN, ids)
    gcs, asm, rng = mc.MavlinkCodec(255, 190), nb.NeighbourAssembler(ids), np.random.default_rng(0)
    tables, frames, heartbeats = [], 0, 0
    for k in range(1, int(round(seconds / dt)) + 1):
        t = k * dt
        vehicle.tick(t, dt, rng)
        for f in ep.telemetry(t, t, lambda: table):
            for r in gcs.parse(f):
                if r.name == "HEARTBEAT":
                    heartbeats += 1
                elif r.name == "NAMED_VALUE_FLOAT":
                    frames += 1
                    if (done := asm.feed(1, r.message)) is not None:
                        tables.append(done)
    return tables, frames, heartbeats, ep.counters.tables_deferred


def test_a_case_study_table_keeps_its_rate():
    tables, frames, heartbeats, deferred = fly(11)  # 6 + 6: at most 11 neighbours
    assert len(tables) == 2 * heartbeats  # 2 Hz tables, 1 Hz heartbeats
    assert deferred == 0 and all(len(t) == 11 for t in tables)


def test_a_big_table_stays_within_the_budget_and_complete():
    tables, frames, heartbeats, deferred = fly(40, seconds=4.0)
    # 41 frames a table: one per 41/32 = 1.28 s; at 2 Hz due at 0.02, 0.52, ...: sent at
    # 0.02, 1.52, 3.02 (the next free time after 0.02 + 1.28 = 1.30, 1.52 + 1.28 = 2.80)
    assert len(tables) == 3 and all(len(t) == 40 for t in tables)
    assert frames == 3 * 41 <= TABLE_FRAMES_PER_MISSION_S * 4.0
    assert deferred == 2 * heartbeats - 3
