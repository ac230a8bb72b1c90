"""Figures of episodes, scenes and evaluations (matplotlib, lazy)."""
