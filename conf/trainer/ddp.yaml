# Data-parallel training on several devices (gloo on CPU, nccl on GPUs).
defaults:
  - default
strategy: ddp
devices: 2
