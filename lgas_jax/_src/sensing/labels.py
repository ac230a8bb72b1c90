"""Voxel label codes of the belief grid (docs/DESIGN.md, "Voxel belief")."""

OUTSIDE, UNKNOWN, FREE, OCCUPIED = -1, 0, 1, 2  # outside the interior, unknown, free, occupied
