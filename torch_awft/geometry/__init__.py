"""Geometry layer (numpy/scipy, never torch): meshes and their readers, normals, principal
curvature, frames, anisotropic Laplacians, the eigen-solver, spectral bases, the cache,
precompute and the input functions.  The data path starts here::

    load_mesh → principal_curvature → frames → anisotropic_laplacian(α, θ) → eigenpairs
              → SpectralBases (cached by BasesCache) ; input_functions(mesh) → (N, F)
"""
