"""The reductions of one cell: statistics, stresses, fabric, networks, forces, kinetic
theory and the force-network model (SPEC sections 4-6), orchestrated by ``reduce``."""
