"""The wire contract, pure: key expressions, vocabularies, payloads, MAVLink framing, clock, geodesy."""


def all_payloads():
    """Every registered payload by kind (``protocol.payload.Spec``): the key spaces' payload
    modules (swarm, sim, picture, drill) are imported, which registers them."""
    from groundstation.protocol import drill, picture, sim, swarm  # noqa: F401 (registers)
    from groundstation.protocol.payload import registry

    return registry()
