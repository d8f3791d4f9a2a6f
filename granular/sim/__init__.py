"""The simulation layer: packing, neighbour search, the contact solve, the compiled step
loop and one run (SPEC sections 1-3)."""
