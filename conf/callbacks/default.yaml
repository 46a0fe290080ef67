checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null              # null: <run dir>/checkpoints
  filename: "step{step}-val{val/geo_err:.2f}"
  auto_insert_metric_name: false
  monitor: val/geo_err
  mode: min
  save_top_k: 1
  save_last: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
periodic:
  # last.ckpt every N steps, so a killed run resumes close to where it stopped (ckpt_path=last)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null
  every_n_train_steps: 100
  save_top_k: 0
  save_last: true
  enable_version_counter: false  # always last.ckpt (never last-v1.ckpt beside a stale one)
