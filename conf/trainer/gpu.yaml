defaults:
  - default
accelerator: gpu
devices: 1
max_steps: -1
max_epochs: 2               # paper: "2 epochs is enough" on FAUST_r
val_check_interval: 1000
log_every_n_steps: 25       # loggers and the progress bar read the GPU's values this often
