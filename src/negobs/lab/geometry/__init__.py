"""Geometry evaluations and the thesis reproductions of chapters 5 and 6."""
