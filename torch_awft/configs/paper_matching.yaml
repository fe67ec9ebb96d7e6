# Operators of the paper's matching descriptor (spec §1, §11): the isotropic Laplacian and
# alpha in {100, 300} x theta in {0, 45, 90, 135} degrees (180 == 0), K = 200 eigenpairs.
# frames: "aligned" is the sign-robust default; "reference" reproduces the authors' numbers.
precompute:
  alphas: [100, 300]
  thetas_deg: [0, 45, 90, 135]
  k: 200
  frames: aligned
  include_isotropic: true
  smoothing: 10
  eigen_method: auto
  sigma: -1.0e-5
  cache_dtype: float32
