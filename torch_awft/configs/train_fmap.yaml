# Learned functional maps on FAUST_r (remeshed FAUST, ~5k vertices) with AWFT input channels.
#   python training/train_fmap.py --config configs/train_fmap.yaml --data-root /path/to/data \
#       --cache /tmp/awft_cache --out /tmp/fmap_train      # (--resume continues a run)
#   python training/train_fmap.py --evaluate /tmp/fmap_train/best.pt --data-root /path/to/data \
#       --cache /tmp/awft_cache --out /tmp/fmap_eval       # FAUST_r test pairs among 80-99
# Training: FAUST_r train split shapes 0-69 (subjects 0-6), random ordered pairs; validation
# (checkpoint selection): 10 ordered pairs among 70-79 (held-out subject 7).  The test shapes
# 80-99 are never read by training.  Needs the paper-awft bases (9 operators, K=200) of the 80
# shapes in the cache: `torch-awft precompute .../FAUST_r/off/tr_reg_0[0-7]?.ply
# --config configs/paper_matching.yaml --cache CACHE` (4-15 s per shape on 2 busy cores).
dataset: faust_r
data_root: null       # folder holding FAUST_r/ (default $AWFT_DATA_ROOT)
cache: null           # $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases
method: awft          # input: the untrained 80-channel paper AWFT (paper-awft80)
frames: aligned
seed: 0
threads: 1
shapes:
  train: 0-69
  val: 70-79
model:
  out_channels: 64    # feature size D fed to the fmap layer
  width: 64
  n_blocks: 2         # DiffusionNet-lite blocks (spectral diffusion + MLP)
  k: 30               # eigenfunctions of the functional map
  k_diffusion: 128    # eigenfunctions of the diffusion blocks
  lam: 100.0          # Laplacian-commutativity weight (resolvent mask, as in ULRSSM)
  mask: resolvent
  gamma: 0.5
  dropout: 0.0
train:
  epochs: 20
  pairs_per_epoch: 150        # of the 4,830 ordered pairs, a fresh random subset per epoch
  loss: supervised            # supervised (C_gt from the vts rows) | unsupervised
  bidirectional: true
  lr: 2.0e-3
  weight_decay: 1.0e-4
  lr_schedule: cosine
  lr_min_factor: 0.05
  grad_clip: 1.0
val:
  n_pairs: 10
  seed: 0

# MEASURED (seed 0, 2-core CPU shared with other jobs, load average 6-11, 1 thread, bases
# already in the cache): 16 min 55 s wall in all (peak RSS 2.3 GB): 275 s reading the bases
# and computing the 80 input descriptors (kept in <cache>/fmap_inputs/, so a rerun or resume
# skips them while the descriptor code is unchanged) and ~12 min for 3,000 steps (0.11-0.32
# s/step) with validation.  Validation error (Euclidean on Y / sqrt(area), 10 pairs of
# 70-79): 0.119 (initialised network) -> 0.0283 (best, epoch 13).
# FAUST_r test, all 380 ordered pairs among 80-99 (--evaluate, heat geodesics / sqrt(area)
# on the vts rows): mean error 0.0325; 79.7% of rows within 0.05, 97.8% within 0.10; no
# pair above 0.048.  train.loss: unsupervised with the same budget (12 min 35 s): 0.0377,
# 74.0% / 96.4%.  Matching 0.36-0.45 s per pair (1 thread; 0.40 s of it the exact
# nearest-neighbour point map), AWFT descriptors 2.1-2.8 s per shape.
