defaults:
  - default
accelerator: gpu
devices: 1
max_steps: -1
max_epochs: 2               # paper: "2 epochs is enough" on FAUST_r
val_check_interval: 1000
