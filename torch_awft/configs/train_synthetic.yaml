# Train a DescriptorHead on the untrained 80-channel AWFT of SyntheticHumans (no data files).
#   python training/train.py --config configs/train_synthetic.yaml --out out/train_syn
# Data parallel over 2 processes (same global batch; see training/train.py):
#   python -m torch.distributed.run --standalone --nproc-per-node 2 training/train.py \
#       --config configs/train_synthetic.yaml --out out/train_syn_ddp
# The demo uses this config.  Measured on the 2-core dev machine (shared with other jobs,
# 1 torch thread): see MEASURED at the end of this file.
# The end-to-end variant (AWFT window + head): --model learned_window, with
# synthetic.resolution: 1 (602 vertices; about 1.5 s per step there, ~20x that at 2,402).
dataset: synthetic
synthetic:            # training shapes: 3 subjects x 4 poses, 2,402 vertices each
  n_subjects: 3
  n_poses: 4
  resolution: 2
  seed: 0
synthetic_val:        # validation shapes: held-out subjects 3 and 4 in the training poses
  n_subjects: 5       # (same seed: subjects 0-2 and the poses are the training ones), the
  seed: 0             # FAUST protocol (test subjects 8-9 in the same 10 poses)
preset: paper-awft80
frames: aligned
cache: null           # $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases
seed: 0
threads: 1
model: head
head:
  out_channels: 32
  hidden: [128, 128]
train:
  epochs: 8
  pairs: all_ordered          # 132 ordered pairs
  pairs_per_epoch: 40
  triplets_per_pair: 512
  radius: 0.05                # x sqrt(area): negatives > ~5% of the shape's size away
  hard: {descriptor: 0.5, symmetric: 0.25}
  hard_start_epoch: 1
  loss: triplet
  margin: 0.2
  lr: 3.0e-3
  weight_decay: 1.0e-4
  lr_schedule: cosine
val:
  pairs:                      # one intra- and two inter-subject pairs of unseen subjects
    - [synth_s03_p00, synth_s03_p01]
    - [synth_s03_p00, synth_s04_p00]
    - [synth_s03_p00, synth_s04_p02]
  n_pairs: null
  normalize: column_l2

# MEASURED (seed 0, 2-core shared CPU, 1 thread; rechecked 24 Dec, weights bit-identical
# from fbdbad3 to main): val CMC@1 of the untrained paper-awft80 0.439 -> 0.581 at epoch 6,
# CMC@10 0.743 -> 0.923. That epoch is best.pt, the checkpoint the demo scores.
# After epoch 8 (checkpoint.pt) it is 0.581 / 0.921 (0.5806 vs 0.5810 at epoch 6).
# Wall time 39-44 s with the bases and descriptors cached (35 s inside the trainer at load 5).
# The first run also computes the bases of the 16 shapes, about 1-2 minutes more.
