"""Geometry: the local frame of the mission area (pyproj) and the closest-point-of-approach kernel."""
