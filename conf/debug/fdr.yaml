# @package _global_
# Fast dev run: one train and one val step, no checkpoints or loggers.
trainer:
  fast_dev_run: true
  enable_progress_bar: false
data:
  max_val_pairs: 1
