"""The shelf, its objects, MJCF export and physics."""
