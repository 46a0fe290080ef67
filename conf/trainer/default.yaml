# Lightning Trainer arguments. CPU by default; `trainer=gpu` for one GPU, `trainer=ddp` for several.
_target_: lightning.pytorch.Trainer
accelerator: auto
devices: 1
max_epochs: -1      # no epoch limit: stop at max_steps (the progress bar then counts to it)
max_steps: 1000     # the default CPU schedule: 24 min for all of train.py on 2 cores at 5K vertices
val_check_interval: 250
check_val_every_n_epoch: null
num_sanity_val_steps: 0
log_every_n_steps: 1
gradient_clip_val: null
deterministic: false
precision: 32-true
enable_progress_bar: true
default_root_dir: ${paths.output_dir}
