"""One operator's planner process: its flags, its telemetry turned into a believed network, the
defence against attacks, the alert filter, the best response and its setpoints."""
