# @package _global_
# A few steps at small k (for smoke tests of experiment files).
k: 16
trainer:
  max_steps: 2
  val_check_interval: 2
  limit_val_batches: 1
  enable_progress_bar: false
data:
  max_val_pairs: 1
  max_test_pairs: 2
  progress: false
test_after_fit: false
