"""Rendering, voxel belief, viewpoints, sensor noise."""
