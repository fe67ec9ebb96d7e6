"""Learning layer (torch): the windowed Fourier transform, ``AWFTLayer``, descriptor presets,
heads and the learned functional-map network with its losses."""
