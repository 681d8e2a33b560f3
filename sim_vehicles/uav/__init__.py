"""The PX4-like MAVLink 2 UAV simulator: the process, its MAVLink protocol, telemetry, parameters, FTP."""
