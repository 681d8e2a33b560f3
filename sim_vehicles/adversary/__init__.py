"""Adversary processes on the physics bus: ``sim-vehicles spoofer`` and ``sim-vehicles jammer``."""
