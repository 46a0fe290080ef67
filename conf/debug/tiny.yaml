# @package _global_
# A few steps at small k (for smoke tests of experiment files).
k: 16
torch_threads: 1            # tiny runs are faster on one thread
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
