"""Pure model of the two-layer network: link law, Laplacian, attacks, planning, game."""
