# As paper_matching.yaml, with the authors' sign-dependent face frames (spec §6, §14.1):
# use this to reproduce compute_AWFTdesc numbers exactly.
precompute:
  alphas: [100, 300]
  thetas_deg: [0, 45, 90, 135]
  k: 200
  frames: reference
  include_isotropic: true
  smoothing: 10
  eigen_method: auto
  sigma: -1.0e-5
  cache_dtype: float64
