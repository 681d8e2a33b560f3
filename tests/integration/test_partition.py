"""A Zenoh partition between the UGV side and the UAV side for 5 mission seconds mid-game.

The four processes of a drill started by hand (``test_by_hand``: both simulators, both
planners), but on two sides: two Zenoh routers opened in this test process, router A (the
UGV side: ``sim-vehicles ugv``, ``groundstation plan --team ugv``) and router B (the UAV
side: ``sim-vehicles uav``, ``groundstation plan --team uav``), every process a client of
its side's router only. Router B's one connection to router A goes through a TCP proxy
(``tcp_proxy.TcpProxy``) that the test cuts at update 3 and heals 5 mission seconds later.
Everything between the sides crosses that proxy: the common picture (``picture/**``) and
the physics bus (``sim/**``: beacons and truth; the cut also hides the other side's radios,
as a router restart would). Clients do not scout and the routers' gossip is off, so the
proxy is the only path (checked: observers on each side hear nothing of the other side
while it is cut).

Not run through ``groundstation drill``: the drill's children all connect to the drill's
own hub, so a partition between the sides needs this by-hand topology; the test takes the
drill's other part, fixing mission time 0 once every process has declared itself ready.
"""

from __future__ import annotations

import json
import secrets
import threading
import time

import pytest
import zenoh
from tcp_proxy import TcpProxy
from test_by_hand import Started, alive_with, by_hand_commands, plans

from groundstation.drill.ready import ClockBeacon, ReadyBoard, fix_t0
from groundstation.drill.supervise import free_tcp_port, free_udp_ports
from groundstation.protocol import keys, picture
from groundstation.protocol.clock import MissionClock
from groundstation.transport.zenoh_link import open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

#: Speedup 1 with --stale-s 1 on both planners: the stale threshold is in wall seconds, and
#: at speedup 5 the 5 mission-second cut would be 1 wall s, stale only after 3 (the
#: default). At speedup 1 a picture goes stale 1 mission s after the cut and stays so until
#: the heal, 4 s, which holds one move of each team (each plays every 2 slots = 4 s); 1 s is
#: 5 periods of the planners' picture stream (5 Hz), so no picture goes stale by chance.
SPEEDUP = 1.0
STALE_S = 1.0
UPDATES = 10
SLOT_S = 2.0  # game.slot_s of the case study
READY_S = 60.0  # wall s the four processes get to declare themselves ready (generous)
CUT_AT_S = 2 * SLOT_S  # mission time of update 3: updates 4 (ugv) and 5 (uav) play blind
GAP_S = 5.0  # mission seconds without the link
#: Router B's connect retry (zenoh-config ``connect/retry``; the default starts at 1 s and
#: doubles up to 4 s, so a heal would wait up to 4 s for B's next try).
RETRY = {"period_init_ms": 100, "period_max_ms": 200, "period_increase_factor": 1.5}
#: Wall s allowed around each network event (in-flight samples, the planner's snapshot).
MARGIN_S = 0.25


def router(listen_port: int, connect: list[str] | None = None) -> zenoh.Session:
    """A Zenoh router on 127.0.0.1 (zenohd's role) with no scouting of any kind."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen_port}"]))
    cfg.insert_json5("connect/endpoints", json.dumps(connect or []))
    cfg.insert_json5("connect/retry", json.dumps(RETRY))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")  # no learning of the other router
    return zenoh.open(cfg)


class Sides:
    """Router A, the proxy, router B; an observer client on each side recording arrivals."""

    def __init__(self) -> None:
        self.port_a, self.port_b = free_tcp_port(), free_tcp_port()
        self.hub_a = f"tcp/127.0.0.1:{self.port_a}"
        self.hub_b = f"tcp/127.0.0.1:{self.port_b}"
        self._sessions: list[zenoh.Session] = []
        self._subs: list[zenoh.Subscriber] = []
        self.router_a = self._keep(router(self.port_a))
        self.proxy = TcpProxy(self.port_a)
        self.router_b = self._keep(router(self.port_b, [f"tcp/127.0.0.1:{self.proxy.port}"]))
        self._lock = threading.Lock()
        #: samples from the other side (on A of picture/uav/**, on B of ugv's): (wall time of
        #: arrival, mission time of publication)
        self.arrived: dict[str, list[tuple[float, float]]] = {"A": [], "B": []}
        #: the side's own tracks: (wall time, vehicle, whether its radio heard the other team)
        self.heard: dict[str, list[tuple[float, str, bool]]] = {"A": [], "B": []}
        for side, hub, own, other in (("A", self.hub_a, "ugv", "uav"),
                                      ("B", self.hub_b, "uav", "ugv")):
            obs = self._keep(open_session(connect=[hub], mode="client"))
            self._subs += [obs.declare_subscriber(f"picture/{other}/**", self._recorder(side)),
                           obs.declare_subscriber(f"picture/{own}/track/*",
                                                  self._radios(side, other))]

    def _keep(self, s: zenoh.Session) -> zenoh.Session:
        self._sessions.append(s)
        return s

    def _recorder(self, side: str):
        def on_sample(sample: zenoh.Sample) -> None:
            t_s = picture.decode_picture(sample.payload.to_bytes()).t_s
            with self._lock:
                self.arrived[side].append((time.time(), t_s))
        return on_sample

    def _radios(self, side: str, other: str):
        def on_sample(sample: zenoh.Sample) -> None:
            track = picture.decode_picture(sample.payload.to_bytes())
            hears = any(n.startswith(other) for n in track.neighbours)
            with self._lock:
                self.heard[side].append((time.time(), track.vehicle_id, hears))
        return on_sample

    def times(self, side: str) -> list[tuple[float, float]]:
        with self._lock:
            return list(self.arrived[side])

    def radios(self, side: str) -> list[tuple[float, str, bool]]:
        with self._lock:
            return list(self.heard[side])

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for s in reversed(self._sessions):  # observers, router B, then router A
            if s is self.router_a:
                self.proxy.close()
            s.close()


@pytest.fixture
def sides():
    s = Sides()
    yield s
    s.close()


@pytest.fixture
def procs(tmp_path):
    s = Started(tmp_path / "logs")
    yield s
    s.kill_all()


def rewired(argv: list[str], hub: str) -> list[str]:
    """A by-hand command as a client of ``hub`` only, at :data:`SPEEDUP`, :data:`UPDATES`
    updates, (planners) ``--stale-s`` :data:`STALE_S`, on the clock this test fixes once
    every process is ready (``--t0-from-drill`` instead of the doc's ``--t0-wall``)."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in ("--zenoh-listen", "--zenoh-connect"):
            next(it)  # the doc's one hub endpoint
        elif arg == "--t0-wall":
            out.append("--t0-from-drill")
            next(it)
        elif arg == "--speedup":
            out += [arg, str(SPEEDUP)]
            next(it)
        elif arg == "--updates":
            out += [arg, str(UPDATES), "--stale-s", str(STALE_S)]
            next(it)
        else:
            out.append(arg)
    return [*out, "--zenoh-mode", "client", "--zenoh-connect", hub]


def first_after(times: list[float], t: float) -> float | None:
    return next((x for x in times if x > t), None)


@pytest.mark.drill
@pytest.mark.xdist_group("drills")  # a drill's four processes, on time: not beside another
def test_partition_between_the_sides_mid_game(sides, procs, tmp_path):
    t_test = time.monotonic()
    key = tmp_path / "uav.key"
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    out = tmp_path / "runs"
    cmds = by_hand_commands(key, out, 0, free_udp_ports(6), "0")
    hub = {"ugv-sim": sides.hub_a, "ugv-planner": sides.hub_a,
           "uav-sim": sides.hub_b, "uav-planner": sides.hub_b}
    for name in ("uav-sim", "ugv-sim"):
        procs.start(name, rewired(cmds[name], hub[name]))
        procs.wait_line(name, "zenoh listening on")
    for name in ("uav-planner", "ugv-planner"):
        procs.start(name, rewired(cmds[name], hub[name]))
    # the test in the drill's place, on each side's router: mission time 0 once every
    # process has declared itself ready, the clock published on both sides until the end
    boards = {side: ReadyBoard(r) for side, r in (("A", sides.router_a), ("B", sides.router_b))}
    deadline = time.monotonic() + READY_S
    for name, side in (("ugv-sim", "A"), ("ugv-planner", "A"), ("uav-sim", "B"),
                       ("uav-planner", "B")):
        while boards[side].seen_at(keys.ready_key(name, name.split("-")[0])) is None:
            assert time.monotonic() < deadline, (name, procs.all_logs())
            time.sleep(0.05)
    t0_wall = fix_t0(time.time(), time.time(), None)
    clock = MissionClock(SPEEDUP, t0_wall)
    beacons = [ClockBeacon(r, t0_wall, SPEEDUP) for r in (sides.router_a, sides.router_b)]
    stop_beacons = threading.Event()

    def repeat() -> None:
        while not stop_beacons.is_set():
            for b in beacons:
                b.tick()
            stop_beacons.wait(0.1)

    repeater = threading.Thread(target=repeat, daemon=True)
    repeater.start()

    clock.sleep_until(CUT_AT_S)
    sides.proxy.cut()
    cut_wall, cut_t = time.time(), clock.now_s()  # the link is down from here
    clock.sleep_until(CUT_AT_S + GAP_S)
    heal_wall = time.time()  # and until here
    sides.proxy.heal()

    planners = {n: procs.procs[n] for n in ("uav-planner", "ugv-planner")}
    clock.sleep_until(UPDATES * SLOT_S)
    deadline = time.monotonic() + 15.0
    while any(p.poll() is None for p in planners.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    stop_beacons.set()
    repeater.join(5)
    for b in [*beacons, *boards.values()]:
        b.close()
    logs = procs.all_logs()
    for name, proc in planners.items():
        assert proc.returncode == 0, logs
        assert "joining the game" not in procs.log(name), logs  # up before mission time 0
    assert procs.interrupt("ugv-sim") == 0, logs  # the simulators run until Ctrl-C
    assert procs.interrupt("uav-sim") == 0, logs
    assert alive_with(sides.hub_a) == [] and alive_with(sides.hub_b) == []
    test_s = time.monotonic() - t_test

    # the proxy is the only path: of the other side's picture, what arrives while it is cut
    # was published before the cut (in flight), nothing published since
    resumed = {}
    for side in ("A", "B"):
        times = sides.times(side)
        assert any(t < cut_wall for t, _ in times), side  # the link carried the picture before
        assert [t_s for t, t_s in times if cut_wall < t < heal_wall and t_s > cut_t] == [], side
        resumed[side] = first_after([t for t, _ in times], heal_wall)
        assert resumed[side] is not None, (side, logs)  # and again after the heal
    # and sim/** crosses it too: a radio that stopped hearing the other team while cut does
    # not hear it again until the heal, and by then none hears it (as before and after)
    for side in ("A", "B"):
        heard = sides.radios(side)
        assert any(h for t, _, h in heard if t < cut_wall), (side, logs)
        cut = [(v, h) for t, v, h in heard if cut_wall < t < heal_wall]
        for v in sorted({v for v, _ in cut}):
            mine = [h for u, h in cut if u == v]
            assert mine[-1] is False, (side, v, mine)  # quiet by the heal
            assert mine == sorted(mine, reverse=True), (side, v, mine)  # never heard again
        assert any(h for t, _, h in heard if t > resumed[side]), (side, logs)
    reconnect_s = sides.proxy.forwarded_at[-1] - heal_wall
    assert len(sides.proxy.forwarded_at) == 2 and reconnect_s >= 0  # one link, one reconnect

    uav, ugv = plans(out / "uav" / "plan_uav.jsonl"), plans(out / "ugv" / "plan_ugv.jsonl")
    assert [p["k"] for p in uav] == list(range(1, UPDATES + 1, 2)), logs
    assert [p["k"] for p in ugv] == list(range(2, UPDATES + 1, 2)), logs
    # A plan's picture is taken between its update's start and its record's t_s; expected
    # stale (other team) when that lies after the cut + --stale-s and before the first
    # sample of the other side arrived again on the planner's side; fresh when before the
    # cut + --stale-s or after that arrival; otherwise too close to call.
    stale_seen = {}
    for team, records, side, other in (("uav", uav, "B", "ugv"), ("ugv", ugv, "A", "uav")):
        stale_from = cut_wall + STALE_S + MARGIN_S
        fresh_until = cut_wall + STALE_S - MARGIN_S
        fresh_from = resumed[side] + MARGIN_S
        expected = {}
        for p in records:
            lo, hi = clock.wall_at((p["k"] - 1) * SLOT_S), clock.wall_at(p["t_s"])
            if stale_from < lo and hi < resumed[side] - MARGIN_S:
                expected[p["k"]] = [other]
            elif hi < fresh_until or lo > fresh_from:
                expected[p["k"]] = []
        assert {k for k, s in expected.items() if s} != set(), (team, expected)  # blind moves
        assert sum(1 for s in expected.values() if not s) >= 4, (team, expected)
        for p in records:
            assert p["lost"] == [], p  # own telemetry never crossed the link
            assert p["status"] in ("moved", "shrunk"), p
            if p["k"] in expected:
                assert p["stale"] == expected[p["k"]], (p, expected, logs)
        assert records[-1]["stale"] == [] and records[-2]["stale"] == [], records  # resumed
        assert f"picture of {other} stale, playing on with the last one" in procs.log(
            f"{team}-planner"), logs
        stale_seen[team] = [p["k"] for p in records if p["stale"]]
    print(f"\npartition: stale updates {stale_seen}; router B relinked {reconnect_s:.3f} s "
          f"after the heal; picture back on A {resumed['A'] - heal_wall:.3f} s, on B "
          f"{resumed['B'] - heal_wall:.3f} s after it; test {test_s:.1f} s")


def test_rewired_command_is_a_client_of_its_side_only():
    argv = ["gs", "plan", "case.toml", "--updates", "6", "--zenoh-connect", "tcp/x:1",
            "--speedup", "5.0", "--t0-wall", "1.5"]
    assert rewired(argv, "tcp/127.0.0.1:9") == [
        "gs", "plan", "case.toml", "--updates", str(UPDATES), "--stale-s", str(STALE_S),
        "--speedup", str(SPEEDUP), "--t0-from-drill",
        "--zenoh-mode", "client", "--zenoh-connect", "tcp/127.0.0.1:9"]
    sim = ["sim", "uav", "case.toml", "--zenoh-listen", "tcp/x:1", "--speedup", "5.0"]
    assert rewired(sim, "h") == ["sim", "uav", "case.toml", "--speedup", str(SPEEDUP),
                                 "--zenoh-mode", "client", "--zenoh-connect", "h"]


def test_tcp_proxy_cut_refuses_and_heal_forwards():
    import socket

    with socket.create_server(("127.0.0.1", 0)) as server, \
            TcpProxy(server.getsockname()[1]) as proxy:
        server.settimeout(5)
        c = socket.create_connection(("127.0.0.1", proxy.port), timeout=5)
        s, _ = server.accept()
        s.settimeout(5)
        c.sendall(b"ping")
        assert s.recv(4) == b"ping"
        s.sendall(b"pong")
        assert c.recv(4) == b"pong"
        proxy.cut()
        assert c.recv(4) == b"" and s.recv(4) == b""  # both ends see the link close
        c2 = socket.create_connection(("127.0.0.1", proxy.port), timeout=5)
        c2.settimeout(5)
        assert c2.recv(4) == b""  # refused while cut
        proxy.heal()
        c3 = socket.create_connection(("127.0.0.1", proxy.port), timeout=5)
        s3, _ = server.accept()
        c3.sendall(b"again")
        s3.settimeout(5)
        assert s3.recv(5) == b"again"
        assert proxy.refused == 1 and len(proxy.forwarded_at) == 2
        for x in (c, s, c2, c3, s3):
            x.close()

