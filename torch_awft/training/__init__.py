"""Training inside the package, so that an installed wheel can train.

One loop, :func:`torch_awft.training.loop.run_training` (config and output folder, resume,
versioned checkpoints, metrics log, LR schedule, DDP, time budget), trains a
:class:`~torch_awft.training.loop.TrainingTask` plug-in.  The triplet-head task is
:mod:`torch_awft.training.triplet` (``TripletTask``, its step and the CLI, and the one import
path of its public names), with its configuration (:mod:`.triplet_config`), data
(:mod:`.triplet_data`), model and objective (:mod:`.triplet_model`) and validation
(:mod:`.triplet_validation`); the functional-map task :mod:`torch_awft.training.fmap`
(``FmapTask``) is laid out the same way (:mod:`.fmap_config`, :mod:`.fmap_data`,
:mod:`.fmap_model`).  Shared by every task: :mod:`torch_awft.training.common` (layered configs,
atomic outputs, metrics log, LR schedule, cache folder, logging),
:mod:`torch_awft.training.checkpoints` (the one ``load_checkpoint``, the start-or-resume check,
generator states) and :mod:`torch_awft.training.distributed` (torchrun / DDP).  The scripts in
the repository's ``training/`` folder are thin wrappers over these modules."""
