"""One example of every registered payload kind (shared by the protocol tests)."""

from groundstation.protocol.drill import DrillClock
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord
from groundstation.protocol.sim import AdversaryReport, Beacon, GnssSpoof, Jam, Truth
from groundstation.protocol.swarm import Command, EstimatorReport, Setpoint, VehicleState

STATE = VehicleState("ugv1", "ugv", 12.5, (1.0, 3.5, 0.0), 47.39777, 8.5456, 488.0,
                     (0.1, -0.2, 0.0), 6, 16, 0.6, {"ugv2": 0.4, "uav1": 1.0}, "offboard",
                     True, 3)
SPOOF = GnssSpoof("uav2", "spoofer", -110.0, (2.0, 0.6, 3.4), None, 5.0)
TRACK = PictureTrack("uav", "uav1", 3.0, (1.0, 2.0, 3.0), {"ugv1": 0.7}, "offboard", True, True,
                     0.1)
PLAN = PlanRecord("ugv", 4, 6.0, 0.5, 0.6, 0.55, "shrunk", "", 12.0, 9.0, 30.0,
                  {"ugv1": (1.0, 2.0, 0.0)}, ("ugv2",), ())
EXAMPLES = [
    STATE,
    Setpoint((2.0, 3.0, 0.0), 4.0),
    Command("arm", 1.0),
    Truth("uav3", "uav", 2.0, (4.0, 0.0, 2.6), (0.0, 0.5, 0.0)),
    Beacon("ugv6", "ugv", 2.2, (11.0, 4.2, 0.0)),
    Jam(links=(("uav1", "ugv4"),), nodes=("ugv2",), until_t_s=30.0, t_s=10.0),
    Jam(),
    SPOOF,
    AdversaryReport("spoofer", "spoof", ("uav2",), True, 12.0, 10.0, None, "hold",
                    {"uav2": (2.0, 0.6, 3.4)}),
    AdversaryReport("jammer", "jam_link", ("uav1", "ugv4"), False, 14.0, 10.0, 14.0, "link", {}),
    Alert("uav", 12.0, 6, "spoofing", ("uav2",), True, {"residual_m": 1.1, "ranges": 3.0},
          "uav2's fix is 1.1 m from where 3 radio ranges put it: frozen"),
    Alert("ugv", 20.0, 10, "jamming", ("uav1", "ugv4"), False, {}, "link uav1-ugv4 heard again"),
    TRACK,
    EstimatorReport("ugv3", "ugv", 12.5, True, 4.2, 0.3, 0.35),
    PLAN,
    PlanRecord("uav", 1, 0.0, 0.0, 0.1, None, "connecting", "closing gaps", 1.0, 0.5, 2.0, {},
               (), ("ugv",)),
    DrillClock(1797000000.25, 5.0),
]
