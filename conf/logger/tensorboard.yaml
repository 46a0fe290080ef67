tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: null             # null: the run dir
  name: tensorboard
  version: ""
