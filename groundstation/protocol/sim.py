"""Payloads of the physics bus ``sim/**``: truth, radio beacons, jamming, counterfeit GNSS and
the adversaries' reports (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.protocol import keys
from groundstation.protocol.payload import (
    BOOL,
    NUM,
    OPTNUM,
    PAIRS,
    STR,
    STRS,
    TEXT,
    VEC3,
    VEC3_MAP,
    one_of,
    register,
)
from groundstation.protocol.vocab import AdversaryAction, Vec3


@dataclass(frozen=True)
class Truth:
    """TRUE state of a vehicle on the physics bus (``sim/truth/<id>``); planners never read it."""

    vehicle_id: str
    team: str
    t_s: float
    position_enu_m: Vec3
    velocity_enu_m_s: Vec3

    KIND = "truth"


@dataclass(frozen=True)
class Beacon:
    """A radio beacon (``sim/beacon/<id>``): the transmitter's TRUE position, so that each
    receiver computes the link quality where physics puts it, at the receiver."""

    vehicle_id: str
    team: str
    t_s: float
    position_enu_m: Vec3

    KIND = "beacon"


@dataclass(frozen=True)
class Jam:
    """Jamming noise (``sim/jam/<jammer>``): ``links`` (id pairs) and/or flooded ``nodes``,
    in force until mission time ``until_t_s`` (None: until a later order; a past
    time ends it)."""

    links: tuple[tuple[str, str], ...] = ()
    nodes: tuple[str, ...] = ()
    until_t_s: float | None = None
    t_s: float = 0.0

    KIND = "jam"


@dataclass(frozen=True)
class GnssSpoof:
    """A counterfeit GNSS signal on one vehicle's antenna (``sim/gnss/<id>``).

    ``source`` names the spoofer, ``power_dbm`` its power at the antenna (the sky
    is about -130 dBm), ``position_enu_m`` the position it claims. It replaces
    the same source's earlier signal and lasts until ``until_t_s`` (None: until
    replaced; a past time removes it).
    """

    vehicle_id: str
    source: str
    power_dbm: float
    position_enu_m: Vec3
    until_t_s: float | None = None
    t_s: float = 0.0

    KIND = "gnss"


@dataclass(frozen=True)
class AdversaryReport:
    """What an adversary process actually did (``sim/adversary/<source>``), for the scorer only.

    ``action`` on ``targets`` (the victim; a link's two ends; the flooded node),
    ``active`` whether the attack is in force at mission time ``t_s``, ``since_t_s``
    when it started (None: not yet), ``until_t_s`` when it ended or is planned to end
    (None: to the end), ``strategy`` (spoofer: hold or drag; jammer: link or node),
    ``claimed_enu_m`` the position each spoofed victim's receiver is told now.
    Published at a steady rate while active and once when the attack stops.
    """

    source: str
    action: str
    targets: tuple[str, ...]
    active: bool
    t_s: float
    since_t_s: float | None
    until_t_s: float | None
    strategy: str
    claimed_enu_m: dict[str, Vec3]

    KIND = "adversary"


register(Truth, {"vehicle_id": STR, "team": STR, "t_s": NUM, "position_enu_m": VEC3,
                 "velocity_enu_m_s": VEC3}, key=keys.truth_key("<vehicle>"))
register(Beacon, {"vehicle_id": STR, "team": STR, "t_s": NUM, "position_enu_m": VEC3},
         key=keys.beacon_key("<vehicle>"))
register(Jam, {"links": PAIRS, "nodes": STRS, "until_t_s": OPTNUM, "t_s": NUM},
         key=keys.jam_key("<jammer>"))
register(GnssSpoof, {"vehicle_id": STR, "source": STR, "power_dbm": NUM, "position_enu_m": VEC3,
                     "until_t_s": OPTNUM, "t_s": NUM}, key=keys.gnss_key("<vehicle>"))
register(AdversaryReport, {
    "source": STR, "action": one_of(AdversaryAction), "targets": STRS, "active": BOOL, "t_s": NUM,
    "since_t_s": OPTNUM, "until_t_s": OPTNUM, "strategy": TEXT, "claimed_enu_m": VEC3_MAP},
    key=keys.adversary_key("<source>"))
