# @package _global_
# Shared by every sweep file (not a sweep itself). Run folders are named after the overrides that
# tell the jobs apart (hydra.job.override_dirname); machine-specific ones are left out of the name.
hydra:
  job:
    config:
      override_dirname:
        exclude_keys:
          - sweep
          - debug
          - launcher
          - data.root
          - data.test_root
          - data.n_workers
          - data.num_workers
          - data.progress
          - paths.data_dir
          - paths.cache_dir
          - paths.output_dir
          - trainer.accelerator
          - trainer.devices
          - trainer.enable_progress_bar
          - torch_threads
