"""The shared geometry, the bottom floor: obstacles and their kinds, formation shapes and
their deformation, graphs, the grid of scoped shares. Pure numpy; it imports nothing else
of the project, and every other package may import it (robots to build rows, the world to
check the truth, the scenario spec to validate)."""
