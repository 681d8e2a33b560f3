"""``sim-vehicles uav`` as a process: every refusal reaches its ``--report`` file, commands
from a vehicle's system id are refused, and with ``--signing-state`` a restarted simulator
refuses frames recorded before its restart while a ground station stamping the wall clock
goes on. Frames are packed and signed by pymavlink, not by our codec."""

from __future__ import annotations

import json
import time

from proc_helpers import wait_until
from pymavlink.dialects.v20 import common as C  # noqa: N812
from uav_helpers import KEY, connect, wait_for

ARM = C.MAV_CMD_COMPONENT_ARM_DISARM


def signer(system_id: int = 255, link_id: int = 5, key: bytes | None = KEY) -> C.MAVLink:
    """pymavlink's encoder for one signing stream, stamped from the wall clock now."""
    mav = C.MAVLink(None, srcSystem=system_id, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        mav.signing.sign_outgoing = True
    return mav


def arm(mav: C.MAVLink, value: float = 1.0, force: float = 0.0) -> bytes:
    """COMMAND_LONG ARM_DISARM for uav1 (``force`` 21196: disarm in the air, as PX4 takes it)."""
    return bytes(C.MAVLink_command_long_message(1, 1, ARM, 0, value, force, 0, 0, 0, 0,
                                                0).pack(mav))


def security(path) -> dict:
    """The report's counters ({} before the first write)."""
    try:
        return json.loads(path.read_text())["security"]
    except FileNotFoundError:
        return {}


def acks(conn) -> list[int]:
    """Results of the COMMAND_ACKs for ARM waiting on ``conn`` now."""
    out = []
    while (m := conn.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
        if m.command == ARM:
            out.append(m.result)
    return out


def test_refusals_are_reported_and_a_restart_refuses_recorded_frames(uav_sim, tmp_path):
    state, report = tmp_path / "signing.json", tmp_path / "report.json"
    sim = uav_sim("--signing-state", str(state), "--report", str(report), signing=True)
    conn = connect(sim.base, KEY)
    try:
        wait_for(conn, "HEARTBEAT", 10.0)  # where uav1 sends from: replies go there
        gcs = signer()
        recorded = arm(gcs)  # what an eavesdropper records off the air
        conn.write(recorded)
        assert wait_for(conn, "COMMAND_ACK", 10.0, lambda m: m.command == ARM).result == 0
        conn.write(arm(gcs, 0.0, 21196))  # disarmed again (forced: the UAVs start aloft)
        assert wait_for(conn, "COMMAND_ACK", 10.0, lambda m: m.command == ARM).result == 0
        conn.write(recorded)  # replayed on its own stream
        conn.write(arm(signer(system_id=2)))  # signed, but from uav2's system id
        conn.write(arm(signer(key=None)))  # unsigned
        conn.write(arm(signer(key=bytes(32))))  # another key
        want = {"replayed": 1, "foreign_sysid": 1, "unsigned": 1, "bad_signature": 1,
                "stale_stream": 0}
        wait_until(lambda: all(security(report).get(k) == n for k, n in want.items()),
                   f"the report to count {want}")
        assert acks(conn) == []  # none of them was answered, let alone obeyed
    finally:
        assert sim.stop() == 0
    saved = json.loads(state.read_text())["signing_timestamps"]
    assert int.from_bytes(recorded[-12:-6], "little") < saved["uav1"]
    assert {"uav1", "uav2", "uav3"} <= set(saved)

    again = uav_sim("--signing-state", str(state), "--report", str(report), signing=True,
                    base=sim.base)
    try:
        wait_for(conn, "HEARTBEAT", 10.0)
        conn.write(recorded)  # its stream is new to the restarted simulator: older than saved
        wait_until(lambda: security(report).get("stale_stream") == 1,
                   "the restarted simulator to refuse the recorded frame")
        assert acks(conn) == []
        conn.write(arm(signer()))  # a ground station restarted too: stamped now, newer
        assert wait_for(conn, "COMMAND_ACK", 10.0, lambda m: m.command == ARM).result == 0
    finally:
        assert again.stop() == 0
        conn.close()


def test_without_signing_state_a_restarted_simulator_takes_the_recording(uav_sim):
    """Why the state is kept: a simulator started afresh knows no stream, so a recorded
    frame under a minute old opens one."""
    sim = uav_sim(signing=True)
    conn = connect(sim.base, KEY)
    try:
        wait_for(conn, "HEARTBEAT", 10.0)
        recorded = arm(signer())
        conn.write(recorded)
        assert wait_for(conn, "COMMAND_ACK", 10.0, lambda m: m.command == ARM).result == 0
        assert sim.stop() == 0
        fresh = uav_sim(signing=True, base=sim.base)
        wait_for(conn, "HEARTBEAT", 10.0)
        conn.write(recorded)
        assert wait_for(conn, "COMMAND_ACK", 10.0, lambda m: m.command == ARM).result == 0
        assert fresh.stop() == 0
    finally:
        conn.close()
