"""Spectral layer (numpy/scipy): functional maps, ZoomOut and map conversions between shapes."""
