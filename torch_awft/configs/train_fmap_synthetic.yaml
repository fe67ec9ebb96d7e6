# A tiny deep functional-map run on SyntheticHumans (no data files), for tests and CI.
#   python training/train_fmap.py --config configs/train_fmap_synthetic.yaml --out out/fmap_syn
# 2 subjects x 3 poses at 602 vertices: shapes 0-3 (subject 0, subject 1 pose 0) train,
# 4-5 (subject 1, poses 1-2) validate.  The first run precomputes the bases of the 6 shapes.
dataset: synthetic
synthetic:
  n_subjects: 2
  n_poses: 3
  resolution: 1
  seed: 0
input: awft
frames: aligned
cache: null           # $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases
seed: 0
threads: 1
shapes:
  train: 0-3
  val: 4-5
model:
  out_channels: 32
  width: 32
  n_blocks: 2
  k: 20
  k_diffusion: 60
  lam: 100.0
  mask: resolvent
train:
  epochs: 3
  pairs_per_epoch: 12
  loss: supervised
  coupling_rows: 256
  lr: 3.0e-3
  lr_schedule: cosine
val:
  n_pairs: 2
