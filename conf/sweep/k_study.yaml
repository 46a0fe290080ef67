# @package _global_
# Fig. 12 (left): accuracy against the number of eigenpairs k of the functional map (RFMNet
# defaults otherwise), 3 seeds (15 runs). The paper (FAUST_r): flat beyond k=128.
#   python train.py -m sweep=k_study [data=faust_r]
defaults:
  - _base
  - _self_
hydra:
  sweep:
    dir: multirun/k_study/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      data: humans
      k: 16,32,64,128,200
      seed: 0,1,2
