"""Training inside the package, so that an installed wheel can train: the triplet-head task
(:mod:`torch_awft.training.triplet`) and the shared machinery of the training tasks
(:mod:`torch_awft.training.common`: layered configs, resume checks, atomic checkpoints,
metrics log, LR schedule).  The scripts in the repository's ``training/`` folder are thin
wrappers over these modules."""
