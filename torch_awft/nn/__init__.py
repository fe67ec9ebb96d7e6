"""Learning layer (torch modules)."""
