"""Cost of Zenoh security: session open and first link, put-to-sample latency, TCP vs mTLS+ACL.

    .venv/bin/python benchmarks/zenoh_tls.py [--rounds 20]

Prints medians over ``--rounds`` pairs of sessions on loopback (numbers in docs/security.md).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time

from groundstation.protocol.keys import setpoint_key
from groundstation.security import init_security_dir, zenoh_config_for
from groundstation.transport.zenoh_link import listen_locators, open_session

KEY = setpoint_key("ugv", "ugv1")


def one_round(security_dir: str | None) -> tuple[float, float, float]:
    """(open s, open + first link s, median put->sample latency s) for one session pair."""
    sec = ((lambda role: zenoh_config_for(role, f"{security_dir}/{role}")) if security_dir
           else (lambda r: None))
    t0 = time.perf_counter()
    a = open_session(security=sec("ugv-sim"))
    t_open = time.perf_counter() - t0
    got = threading.Event()
    stamps: list[float] = []

    def on_sample(_s) -> None:
        stamps.append(time.perf_counter())
        got.set()

    sub = a.declare_subscriber(KEY, on_sample)
    t1 = time.perf_counter()
    b = open_session(connect=listen_locators(a), security=sec("ugv-planner"))
    while not list(b.info.peers_zid()):
        time.sleep(0.001)
    t_link = time.perf_counter() - t1 + t_open
    time.sleep(0.2)  # the subscription reaches b
    lat = []
    for _ in range(50):
        got.clear()
        sent = time.perf_counter()
        b.put(KEY, b"x" * 100)
        if got.wait(2.0):
            lat.append(stamps[-1] - sent)
    sub.undeclare()
    b.close()
    a.close()
    return t_open, t_link, statistics.median(lat) if lat else float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--rounds", type=int, default=20)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d, _ = init_security_dir(f"{tmp}/keys")
        for name, sec in (("tcp", None), ("mtls+acl", str(d.path))):
            rows = [one_round(sec) for _ in range(args.rounds)]
            o, lk, la = (statistics.median(c) for c in zip(*rows, strict=True))
            print(f"{name:9s} open {o * 1e3:6.1f} ms  open+link {lk * 1e3:6.1f} ms  "
                  f"put->sample {la * 1e6:6.0f} us  (median of {args.rounds})")


if __name__ == "__main__":
    main()
