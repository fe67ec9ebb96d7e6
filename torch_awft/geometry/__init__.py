"""Geometry layer (numpy/scipy only)."""
