"""Cameras and ray-primitive intersection."""
