checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null              # null: <run dir>/checkpoints
  filename: "step{step}-val{val/geo_err:.2f}"
  auto_insert_metric_name: false
  monitor: val/geo_err
  mode: min
  save_top_k: 1
  save_last: true
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
