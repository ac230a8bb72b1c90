"""Viewpoint search, blocking scores, removal, methods and the episode program."""
