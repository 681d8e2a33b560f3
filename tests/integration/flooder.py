"""A flooder for the fault tests: malformed UDP datagrams and garbage Zenoh payloads at a rate.

Started by tests/integration/test_faults.py as its own process (its own process group) and
stopped with SIGTERM; on the way out, and every half second meanwhile, it writes what it
sent to ``--stats`` (JSON: counts per target, wall seconds, achieved rates), so a test
reads the achieved rate even if the flooder had to be killed.

Datagrams (``--udp HOST:PORT``, repeatable; ``--udp-rate`` per second in all): random bytes,
MAVLink 2 frames cut short, frames with a wrong checksum, frames of message ids no dialect
has, and empty datagrams, sent from one socket. Zenoh payloads (``--zenoh-connect``,
``--zenoh-rate`` per second): random bytes, truncated JSON of real payloads, valid JSON of
the wrong kind, non-objects and NaN on ``swarm/<team>/<id>/{state,setpoint,cmd}`` of the
team's vehicles and of a vehicle that does not exist. Nothing here is a valid command.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import struct
import sys
import time
from pathlib import Path

#: Payloads of each kind generated up front and cycled (the send loop only sends).
POOL = 512


def _mavlink_frame(msg_id: int, payload: bytes, seq: int) -> bytes:
    """A MAVLink 2 frame of ``payload`` with a checksum that is (almost surely) wrong."""
    head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, 1, 1,
                       msg_id & 0xFFFF, msg_id >> 16)
    return head + payload + struct.pack("<H", (seq * 7919) & 0xFFFF)


def udp_garbage(rng: random.Random) -> list[bytes]:
    """A mixed pool of malformed datagrams."""
    pool: list[bytes] = []
    for i in range(POOL):
        kind = i % 5
        if kind == 0:  # random bytes
            pool.append(rng.randbytes(rng.randint(1, 280)))
        elif kind == 1:  # a frame cut short (the header promises more than comes)
            frame = _mavlink_frame(rng.choice([0, 11, 84]), rng.randbytes(40), i)
            pool.append(frame[:rng.randint(3, len(frame) - 1)])
        elif kind == 2:  # a whole frame of a real id (COMMAND_LONG) with a bad checksum
            pool.append(_mavlink_frame(76, rng.randbytes(33), i))
        elif kind == 3:  # a frame of an id no dialect defines
            pool.append(_mavlink_frame(0xFFF0 + i % 15, rng.randbytes(20), i))
        else:  # several broken frames in one datagram, and now and then an empty one
            pool.append(b"" if i % 25 == 4 else b"".join(
                _mavlink_frame(rng.randint(0, 300), rng.randbytes(rng.randint(0, 60)), i + j)[:-1]
                for j in range(3)))
    return pool


def zenoh_garbage(rng: random.Random, team: str, vehicles: list[str]) -> list[tuple[str, bytes]]:
    """A mixed pool of (key, payload) that no receiver may take for a real message."""
    real = {
        "state": json.dumps({"v": 1, "kind": "state", "vehicle_id": vehicles[0], "team": team,
                             "t_s": 1.0, "position_enu_m": [1.0, 2.0, 0.0]}).encode(),
        "setpoint": b'{"v":1,"kind":"setpoint","position_enu_m":[100.0,100.0,0.0],"t_s":1.0}',
        "cmd": b'{"v":1,"kind":"cmd","command":"disarm","t_s":1.0}',
    }
    wrong_kind = {"state": real["cmd"], "setpoint": real["cmd"], "cmd": real["setpoint"]}
    pool: list[tuple[str, bytes]] = []
    for i in range(POOL):
        channel = ("state", "setpoint", "cmd")[i % 3]
        vid = vehicles[i % len(vehicles)] if i % 11 else f"{team}99"
        key = f"swarm/{team}/{vid}/{channel}"
        kind = (i // 3) % 6
        if kind == 0:
            payload = rng.randbytes(rng.randint(1, 200))
        elif kind == 1:  # a real payload cut short: not JSON
            payload = real[channel][:rng.randint(1, len(real[channel]) - 1)]
        elif kind == 2:  # valid JSON of another kind
            payload = wrong_kind[channel]
        elif kind == 3:  # JSON, but no object
            payload = rng.choice([b"[]", b"null", b"42", b'"setpoint"'])
        elif kind == 4:  # the right kind with a non-finite or missing field
            payload = real[channel].replace(b"1.0", b"NaN", 1) if channel != "state" \
                else real["state"]  # a state without most of its fields
        else:  # a version from the future
            payload = real[channel].replace(b'"v": 1', b'"v": 99').replace(b'"v":1', b'"v":99')
        pool.append((key, payload))
    return pool


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--udp", action="append", default=[], metavar="HOST:PORT")
    p.add_argument("--udp-rate", type=float, default=10_000.0, help="datagrams per second in all")
    p.add_argument("--zenoh-connect", default=None, metavar="ENDPOINT")
    p.add_argument("--zenoh-rate", type=float, default=2_000.0, help="payloads per second")
    p.add_argument("--team", default="ugv")
    p.add_argument("--vehicles", default="ugv1,ugv2,ugv3,ugv4,ugv5,ugv6")
    p.add_argument("--stats", type=Path, required=True)
    p.add_argument("--seed", type=int, default=12)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    rng = random.Random(a.seed)
    targets = []
    for t in a.udp:
        host, _, port = t.rpartition(":")
        targets.append((host, int(port)))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    datagrams = udp_garbage(rng)
    session = pubs = None
    puts: list[tuple[str, bytes]] = []
    if a.zenoh_connect:
        sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
        from groundstation.transport.zenoh_link import open_session

        session = open_session(None, [a.zenoh_connect])
        puts = zenoh_garbage(rng, a.team, a.vehicles.split(","))
        pubs = {k: session.declare_publisher(k) for k in {k for k, _ in puts}}
    sent = {f"{h}:{p}": 0 for h, p in targets}
    errors = {"udp": 0, "zenoh": 0}
    zenoh_sent = 0
    t0 = time.monotonic()
    last_stats = t0

    def write_stats(now: float) -> None:
        wall = max(now - t0, 1e-9)
        doc = {"wall_s": wall, "udp_sent": sent, "udp_rate_hz": sum(sent.values()) / wall,
               "zenoh_sent": zenoh_sent, "zenoh_rate_hz": zenoh_sent / wall, "errors": errors,
               "pid": os.getpid()}
        tmp = a.stats.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc))
        tmp.replace(a.stats)

    print(f"flooder: {len(targets)} UDP targets at {a.udp_rate:g}/s, zenoh "
          f"{a.zenoh_connect or 'off'} at {a.zenoh_rate:g}/s", flush=True)
    i = j = 0
    while not stop:
        now = time.monotonic()
        due_udp = int(a.udp_rate * (now - t0)) - sum(sent.values()) if targets else 0
        for _ in range(min(due_udp, 2000)):
            host_port = targets[i % len(targets)]
            try:
                sock.sendto(datagrams[i % len(datagrams)], host_port)
                sent[f"{host_port[0]}:{host_port[1]}"] += 1
            except BlockingIOError:
                break
            except OSError:  # e.g. ICMP port unreachable from a socket that closed
                errors["udp"] += 1
                sent[f"{host_port[0]}:{host_port[1]}"] += 1  # counted as due, not retried
            i += 1
        due_zenoh = int(a.zenoh_rate * (now - t0)) - zenoh_sent if pubs else 0
        for _ in range(min(due_zenoh, 500)):
            key, payload = puts[j % len(puts)]
            try:
                pubs[key].put(payload)
            except Exception:  # noqa: BLE001 - count any refusal, keep flooding
                errors["zenoh"] += 1
            zenoh_sent += 1
            j += 1
        if now - last_stats >= 0.5:
            last_stats = now
            write_stats(now)
        time.sleep(0.0005)
    write_stats(time.monotonic())
    if session is not None:
        for pub in pubs.values():
            pub.undeclare()
        session.close()
    sock.close()
    print(f"flooder: stopped: {a.stats.read_text()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
