"""Scale-out: shape collections on a Dask cluster (per-operator tasks, manifest, atomic cache)."""
