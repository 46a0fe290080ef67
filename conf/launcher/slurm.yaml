# @package _global_
# Run a multirun sweep as SLURM jobs: python train.py -m launcher=slurm sweep=k_study
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 720
    gpus_per_node: 1
    tasks_per_node: 1
    cpus_per_task: 8
    mem_gb: 32
    nodes: 1
    partition: null
    name: ${hydra.job.name}
