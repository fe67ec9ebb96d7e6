"""Training loops of the package's learned models."""
