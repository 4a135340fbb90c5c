"""Geometry: poses, residuals of the paper's metric, pose streams in time."""
