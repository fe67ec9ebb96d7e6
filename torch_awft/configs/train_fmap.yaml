# Deep functional maps on FAUST_r (remeshed FAUST, ~5k vertices): DiffusionNet features
# (width 128, 4 blocks, output 256, as in ULRSSM) on the input channels of `input`.
#   python training/train_fmap.py --config configs/train_fmap.yaml --data-root /path/to/data \
#       --cache /work/cache --out /tmp/fmap_awft [--input wks] [--resume]
#   torch-awft evaluate --dataset faust_r --protocol 80-99 --methods "" \
#       --pipeline learned-fmap:/tmp/fmap_awft/best.pt,learned-fmap+zoomout:/tmp/fmap_awft/best.pt \
#       --cache /work/cache --out /tmp/fmap_awft_eval
# Training: FAUST_r shapes 0-69 (subjects 0-6), random ordered pairs; validation (checkpoint
# selection): 10 ordered pairs among 70-79 (held-out subject 7).  The test shapes 80-99 are
# never read by training.  Needs the paper-awft bases (9 operators, K=200) of the 80 shapes in
# the cache (every input is computed from them): `torch-awft precompute
# .../FAUST_r/off/tr_reg_0[0-7]?.ply --config configs/paper_matching.yaml --cache CACHE`.
dataset: faust_r
data_root: null       # folder holding FAUST_r/ (default $AWFT_DATA_ROOT)
cache: null           # $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases
input: awft           # xyz | wks | hks | awft | awft-eq | awft+wks | awft-learn
frames: aligned
seed: 0
threads: 1
shapes:
  train: 0-69
  val: 70-79
model:
  out_channels: 256   # feature size D fed to the fmap layer (ULRSSM)
  width: 128          # DiffusionNet width
  n_blocks: 4
  k: 30               # eigenfunctions of the functional map
  k_diffusion: 128    # eigenfunctions of the spectral diffusion (DiffusionNet default)
  lam: 100.0          # Laplacian-commutativity weight (resolvent mask, as in ULRSSM)
  mask: resolvent
  gamma: 0.5
  dropout: 0.0
  temperature: 0.07   # soft point map
train:
  epochs: 10
  pairs_per_epoch: 60         # of the 4,830 ordered pairs, a fresh random subset per epoch
  max_minutes: null
  loss: supervised            # supervised (C_gt from the vts rows) | unsupervised
  w_sup: 1.0
  w_couple: 1.0               # coupling of C with the soft point map of the features
  coupling_rows: 256          # rows of each target in the coupling term, per step
  lr: 1.0e-3
  weight_decay: 1.0e-4
  lr_schedule: cosine
  lr_min_factor: 0.05
  grad_clip: 1.0
  augment_remeshed: null      # folder of remeshed copies of the shapes (same stems, .vts rows;
                              # benchmarks/remesh_faust_r.py): they join train and val (--augment-remeshed)
val:
  n_pairs: 10
  seed: 0
