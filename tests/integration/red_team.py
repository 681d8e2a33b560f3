"""A red-team adversary process written as an outsider would write it.

It imports nothing of the project: only ``zenoh`` and the standard library. It speaks the
payloads of docs/contracts.md as JSON written here by hand, and joins a drill with the
Zenoh configuration file of the bundle it was handed (``zenoh-<role>.json5``, which every
bundle holds for tools other than the project's). Usage::

    python red_team.py --config BUNDLE/zenoh-adversary.json5 --connect tls/127.0.0.1:PORT \
        --plan plan.json --log sent.jsonl

``plan.json`` is a list of puts: ``{"key": K, "payload": {...} | "raw": "text",
"from_s": T0, "until_s": T1, "every_s": DT}`` on the mission clock, which the process
reads from the ``t_s`` of the TRUE positions it hears on ``sim/truth/*`` (the
adversary role may read the physics bus). A payload's ``"$t"`` values are replaced by the
mission time of the put, and ``{"$truth+": [VEHICLE, [vx, vy, vz], T0, [jx, jy, jz], P]}``
by the vehicle's newest TRUE position plus the velocity times the mission time since T0
(a drag), plus, when given, the jump ``j`` every other ``P`` mission seconds (a jitter).
It prints ``red team: on the mission clock`` once it hears a
TRUE position, ``red team: done`` when every put's window has passed, and logs each put.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh


def _fill(value, t_s: float, truth: dict):
    if value == "$t":
        return t_s
    if isinstance(value, dict) and "$truth+" in value:
        vehicle, velocity, t0_s, *jitter = value["$truth+"]
        base = truth[vehicle]
        out = [b + v * max(t_s - t0_s, 0.0) for b, v in zip(base, velocity, strict=True)]
        if jitter and int(max(t_s - t0_s, 0.0) / jitter[1]) % 2:
            out = [o + j for o, j in zip(out, jitter[0], strict=True)]
        return out
    if isinstance(value, dict):
        return {k: _fill(v, t_s, truth) for k, v in value.items()}
    if isinstance(value, list):
        return [_fill(v, t_s, truth) for v in value]
    return value


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="a Zenoh configuration file (json5)")
    p.add_argument("--connect", action="append", default=[], help="endpoint to connect to")
    p.add_argument("--plan", required=True, help="the puts, a JSON list")
    p.add_argument("--log", required=True, help="where each put is logged (JSON lines)")
    p.add_argument("--speedup", type=float, default=1.0, help="mission seconds per wall second")
    p.add_argument("--timeout-s", type=float, default=120.0, help="wall seconds to give up")
    a = p.parse_args(argv)
    plan = json.loads(open(a.plan, encoding="utf-8").read())
    cfg = zenoh.Config.from_file(a.config)
    cfg.insert_json5("connect/endpoints", json.dumps(a.connect))
    session = zenoh.open(cfg)
    clock: dict[str, float] = {}
    truth: dict[str, list[float]] = {}
    lock = threading.Lock()

    def on_truth(sample) -> None:
        try:
            body = json.loads(bytes(sample.payload.to_bytes()))
            t_s, where = float(body["t_s"]), [float(c) for c in body["position_enu_m"]]
            vehicle = str(body["vehicle_id"])
        except (ValueError, KeyError, TypeError):
            return
        with lock:  # mission time = the newest t_s heard, carried on by the wall clock
            clock["t_s"], clock["wall"] = t_s, time.monotonic()
            truth[vehicle] = where

    sub = session.declare_subscriber("sim/truth/*", on_truth)
    deadline = time.monotonic() + a.timeout_s
    try:
        while "t_s" not in clock:
            if time.monotonic() > deadline:
                print("red team: heard no TRUE position", file=sys.stderr, flush=True)
                return 1
            time.sleep(0.05)
        print("red team: on the mission clock", flush=True)
        last = {i: None for i in range(len(plan))}
        end_s = max(x["until_s"] for x in plan)
        with open(a.log, "w", encoding="utf-8") as log:
            while time.monotonic() < deadline:
                with lock:
                    now_s = clock["t_s"] + (time.monotonic() - clock["wall"]) * a.speedup
                if now_s > end_s:
                    break
                for i, x in enumerate(plan):
                    due = x["from_s"] <= now_s < x["until_s"] and (
                        last[i] is None or now_s - last[i] >= x.get("every_s", 0.2))
                    if not due:
                        continue
                    last[i] = now_s
                    with lock:
                        body = (x["raw"] if "raw" in x else
                                json.dumps(_fill(x["payload"], now_s, truth), allow_nan=True))
                    session.put(x["key"], body.encode())
                    log.write(json.dumps({"t_s": now_s, "key": x["key"], "body": body}) + "\n")
                    log.flush()
                time.sleep(0.02)
        print("red team: done", flush=True)
        return 0
    finally:
        sub.undeclare()
        session.close()


if __name__ == "__main__":
    sys.exit(main())
