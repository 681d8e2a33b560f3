"""The wire contract, pure: key expressions, vocabularies, payloads, MAVLink framing, clock, geodesy."""
