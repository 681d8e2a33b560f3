"""MavsdkTeamLink's pure parts: mavlink_direct's NAMED_VALUE_FLOAT JSON, problem lines."""

from __future__ import annotations

import json

import pytest

from groundstation.protocol import mavlink_neighbours as nb
from groundstation.transport.c2 import C2Spec, GeoOrigin
from groundstation.transport.mavsdk_team import MavsdkTeamLink, NamedValueFloat, failure, named_value_float

MISSION_IDS = ("uav1", "uav2", "uav3", "ugv1")


def spec(address: str) -> C2Spec:
    return C2Spec(team="uav", transport="mavlink", vehicle_ids=("uav1", "uav2", "uav3"),
                  mission_vehicle_ids=MISSION_IDS, origin=GeoOrigin(47.4, 8.5, 488.0),
                  address=address)


def direct_json(name: str, time_boot_ms: int, value: float) -> str:
    """fields_json as MAVSDK 4.1's mavlink_direct delivers a NAMED_VALUE_FLOAT."""
    return json.dumps({"message_id": 251, "message_name": "NAMED_VALUE_FLOAT", "name": name,
                       "time_boot_ms": time_boot_ms, "value": value})


def test_named_value_float_of_mavlink_direct_json():
    text = ('{"message_id":251,"message_name":"NAMED_VALUE_FLOAT","name":"nb_uav1",'
            '"time_boot_ms":2115,"value":0.059900350868701935}')  # captured from MAVSDK 4.1
    assert named_value_float(text) == NamedValueFloat("nb_uav1", 2115, 0.059900350868701935)
    for bad in ("", "{", "[]", '{"name": "nb_n"}', '{"name":"x","time_boot_ms":"a","value":1}',
                '{"name":"x","time_boot_ms":1,"value":null}'):
        assert named_value_float(bad) is None


def test_the_simulators_burst_decodes_to_the_same_table_as_pymavlink():
    table = {"uav1": 0.25, "ugv1": 1.0}
    msgs = nb.encode_neighbours(4200, table, MISSION_IDS)
    asm = nb.NeighbourAssembler(MISSION_IDS)
    out = [asm.feed(2, named_value_float(direct_json(m.name, m.time_boot_ms, m.value)))
           for m in msgs]
    assert out[:-1] == [None] * (len(msgs) - 1) and out[-1] == table
    # a lost entry: the count does not match, no table, counted
    asm.feed(2, named_value_float(direct_json("nb_uav1", 4700, 0.25)))
    assert asm.feed(2, named_value_float(direct_json("nb_n", 4700, 2.0))) is None
    assert asm.incomplete == 1


class _Err(Exception):
    def __init__(self, name: str) -> None:
        self.result = type("R", (), {"name": name})()


def test_failure_lines_name_vehicle_call_result_and_hint():
    assert failure("uav2", "offboard.start", _Err("COMMAND_DENIED")) == (
        "uav2: MAVSDK offboard.start failed: COMMAND_DENIED (the vehicle refused it)")
    line = failure("uav1", "action.arm", _Err("TIMEOUT"))
    assert line.startswith("uav1: MAVSDK action.arm failed: TIMEOUT") and "--no-signing" in line
    assert failure("uav3", "x", RuntimeError("boom")) == "uav3: MAVSDK x failed: boom"


def test_link_before_start_is_inert_and_refuses_udpout():
    with pytest.raises(ValueError, match="udpin"):
        MavsdkTeamLink(spec("udpout://127.0.0.1:14540"))
    link = MavsdkTeamLink(spec("udpin://127.0.0.1:24540"))
    assert link.vehicles == ("uav1", "uav2", "uav3")
    assert link.urls["uav3"] == "udpin://127.0.0.1:24542"
    link.send_setpoint("uav1", (0.0, 0.0, 3.0))
    link.engage("uav1")
    assert link.tracks() == {} and link.problems() == []
    link.close()
    link.close()
