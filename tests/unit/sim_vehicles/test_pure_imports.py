"""The simulator's models and the JSON side of the protocol are pure: importing them opens no I/O stack."""

import subprocess
import sys

PURE = ["sim_vehicles.kinematics", "sim_vehicles.gnss", "sim_vehicles.radio",
        "sim_vehicles.vehicle", "groundstation.protocol.clock", "groundstation.protocol.keys",
        "groundstation.protocol.picture", "groundstation.protocol.sim", "groundstation.protocol.swarm",
        "groundstation.protocol.geodesy", "groundstation.protocol.tlog"]
FORBIDDEN = ["zenoh", "socket", "pymavlink", "matplotlib"]


def test_pure_modules_load_no_sockets_or_zenoh():
    code = (f"import sys\nfor m in {PURE!r}: __import__(m)\n"
            f"print([m for m in {FORBIDDEN!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout.strip()
    assert out == "[]"
