"""The package version (base layer, so that the CLI can print it without the facade)."""

__version__ = "0.2.0"
