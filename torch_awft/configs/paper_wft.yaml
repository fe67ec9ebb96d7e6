# The isotropic operator only (the WFT descriptor of the authors' demo, spec §10), K = 200.
precompute:
  alphas: []
  thetas_deg: []
  k: 200
  include_isotropic: true
