"""What a game writes: results.json (one builder, simulate and drill alike) and its figures."""
