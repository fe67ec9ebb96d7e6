# Train a DescriptorHead on the untrained 80-channel AWFT of the MPI-FAUST registrations.
#   python training/train.py --config configs/train_faust.yaml --data-root /path/to/data \
#       --out out/train_faust            # (--resume continues an interrupted run)
# Training: registrations 0-79 (subjects 0-7, all 10 poses); validation: test shapes
# (subjects 8-9, the same poses), tr_reg_080 -> 081, 082 (same subject) and -> 091, 092.
# Budget (2-core CPU machine shared with other jobs, 1 torch thread): see MEASURED below.
# Needs the bases of the 85 shapes in the cache: the first run computes them, about 10-20 s
# per shape (15-30 min, once; `torch-awft precompute` can do it beforehand).
dataset: faust
data_root: null       # folder holding MPI-FAUST/ (default $AWFT_DATA_ROOT)
cache: null           # $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases
descriptor_cache: true
preset: paper-awft80
frames: aligned
seed: 0
threads: 1
model: head
head:
  out_channels: 32
  hidden: [128, 128]
  dropout: 0.0
train:
  split: train                # tr_reg_000 ... tr_reg_079
  epochs: 20
  pairs: all_ordered          # 6,320 ordered pairs, a fresh random 120 each epoch
  pairs_per_epoch: 120
  triplets_per_pair: 1024
  radius: 0.05                # x sqrt(area) ~ 6-7 cm: negatives beyond it (edge paths)
  hard: {descriptor: 0.5, symmetric: 0.25}   # the remaining 25% are uniform
  hard_start_epoch: 1
  loss: triplet
  margin: 0.2
  lr: 3.0e-3
  weight_decay: 1.0e-4
  lr_schedule: cosine
  lr_min_factor: 0.05
val:
  split: test
  pairs:
    - [tr_reg_080, tr_reg_081]
    - [tr_reg_080, tr_reg_082]
    - [tr_reg_080, tr_reg_091]
    - [tr_reg_080, tr_reg_092]
  n_pairs: null
  n_queries: 2000             # a fixed seeded subset of the 6,890 vertices per pair
  normalize: column_l2

# MEASURED (seed 0, 2-core CPU shared with other jobs, 1 thread, bases already cached):
#   this config (20 epochs x 120 pairs = 2,400 steps): 9 min 06 s wall, of which 3 min 28 s
#   computing the 85 input descriptors (cached afterwards: ~15 s) and ~5.5 min training and
#   validation (0.13-0.15 s per step); peak memory 1.0 GB.
#   Validation CMC@1 (2,000 queries x 4 pairs): untrained AWFT 0.1401 -> 0.2315 (best, epoch 19;
#   CMC@10 0.390 -> 0.636).
#   30 epochs x 200 pairs (6,000 steps, 13.5 min wall under load) reached only 0.2326
#   (CMC@10 0.652): the head saturates, so the smaller budget is the default.
