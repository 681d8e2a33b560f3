"""The one door to C2 links: C2Spec validation, the kind registry, lazy MAVSDK, bad --c2."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from groundstation.transport import c2
from groundstation.transport.c2 import C2Error, C2Spec, GeoOrigin, open_team_link, register_link

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
MISSION_IDS = ("uav1", "uav2", "ugv1", "ugv2")


def spec(**changes) -> C2Spec:
    fields = dict(team="uav", transport="mavlink", vehicle_ids=("uav1", "uav2"),
                  mission_vehicle_ids=MISSION_IDS, origin=ORIGIN, address="udpin://127.0.0.1:0")
    return C2Spec(**{**fields, **changes})


@pytest.mark.parametrize("changes, needle", [
    ({"signing_key": b"short"}, "--signing-key must be 32 bytes"),
    ({"speedup": 0.0}, "--speedup must be a finite number in (0, 1000]"),
    ({"vehicle_ids": ("uav9",)}, "['uav9'] of team uav are not in the mission"),
    ({"vehicle_ids": ()}, "team uav has no vehicles"),
    ({"transport": "can"}, "transport must be one of"),
    ({"origin": GeoOrigin(float("nan"), 8.5, 488.0)}, "origin must be finite"),
])
def test_a_bad_spec_is_one_line_value_error(changes, needle):
    with pytest.raises(ValueError) as err:
        spec(**changes)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_spec_is_frozen_and_normalises_sequences():
    s = spec(vehicle_ids=["uav1"], mission_vehicle_ids=list(MISSION_IDS), speedup=5)
    assert s.vehicle_ids == ("uav1",) and s.mission_vehicle_ids == MISSION_IDS
    assert s.speedup == 5.0 and isinstance(s.speedup, float)
    with pytest.raises(AttributeError):
        s.team = "ugv"  # type: ignore[misc]


def test_record_hands_datagrams_to_the_tap_and_survives_a_failing_one():
    got = []
    assert spec().record("uav1", "rx", b"x") is False  # no tap: nothing recorded
    assert spec(tap=lambda *a: got.append(a)).record("uav2", "tx", b"\xfd\x01") is True
    assert got == [("uav2", "tx", b"\xfd\x01")]

    def broken(*_):
        raise OSError("disk full")

    assert spec(tap=broken).record("uav1", "rx", b"x") is False


@pytest.mark.parametrize("kind, transport, needle", [
    ("mavros", "mavlink", "--c2 mavros: unknown C2 link (one of auto, mavsdk, pymavlink, zenoh)"),
    ("zenoh", "mavlink", "--c2 zenoh does not fit team uav (transport mavlink)"),
    ("pymavlink", "zenoh", "--c2 pymavlink does not fit team uav (transport zenoh)"),
    ("mavsdk", "zenoh", "--c2 mavsdk does not fit team uav (transport zenoh)"),
])
def test_unknown_or_unfitting_kind_names_the_flag(kind, transport, needle):
    with pytest.raises(C2Error) as err:
        open_team_link(kind, spec(transport=transport))
    assert str(err.value) == needle


def test_auto_picks_the_kind_of_the_transport():
    assert c2.resolve_kind("auto", "uav", "mavlink").name == "pymavlink"
    assert c2.resolve_kind("auto", "ugv", "zenoh").name == "zenoh"
    assert c2.resolve_kind("mavsdk", "uav", "mavlink").taps_raw is False
    assert c2.resolve_kind("pymavlink", "uav", "mavlink").taps_raw is True


def test_a_zenoh_link_needs_a_session():
    with pytest.raises(C2Error, match="needs an open Zenoh session"):
        open_team_link("zenoh", spec(team="ugv", transport="zenoh", vehicle_ids=("ugv1",)))


def test_a_registered_kind_gets_the_spec_and_the_session(monkeypatch):
    monkeypatch.setattr(c2, "_KINDS", dict(c2._KINDS))
    monkeypatch.setattr(c2, "_FACTORIES", dict(c2._FACTORIES))
    built = []

    class Radio:
        def __init__(self, s: C2Spec, session: object) -> None:
            self.team, self.vehicles = s.team, s.vehicle_ids
            built.append((s, session))

    register_link("radio", Radio, transport="mavlink")
    assert "radio" in c2.link_kinds()
    session = object()
    link = open_team_link("radio", spec(), session=session)
    assert isinstance(link, Radio) and built == [(spec(), session)]
    with pytest.raises(C2Error, match="transport must be one of"):
        register_link("smoke", Radio)
    with pytest.raises(C2Error, match="is a zenoh link, not mavlink"):
        register_link("zenoh", Radio, transport="mavlink")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_opening_a_pymavlink_link_loads_neither_mavsdk_nor_a_recorder_nor_the_mission():
    code = (
        "import sys\n"
        "from groundstation.transport.c2 import C2Spec, GeoOrigin, open_team_link\n"
        "s = C2Spec(team='uav', transport='mavlink', vehicle_ids=('uav1',),\n"
        "           mission_vehicle_ids=('uav1', 'ugv1'), origin=GeoOrigin(47.4, 8.5, 488.0),\n"
        f"           address='udpin://127.0.0.1:{free_udp_port()}')\n"
        "link = open_team_link('pymavlink', s)\n"
        "print(type(link).__name__, link.vehicles)\n"
        "link.close()\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'mavsdk'\n"
        "             or m in ('groundstation.recording', 'groundstation.mission')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["MavlinkTeamLink ('uav1',)", "[]"]


def test_the_mavsdk_kind_is_the_mavsdk_link():
    link = open_team_link("mavsdk", spec(address="udpin://127.0.0.1:24540"))
    try:
        assert type(link).__name__ == "MavsdkTeamLink"
        assert link.urls == {"uav1": "udpin://127.0.0.1:24540", "uav2": "udpin://127.0.0.1:24541"}
    finally:
        link.close()
