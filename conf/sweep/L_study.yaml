# @package _global_
# Fig. 12 (right): accuracy against the number of Meyer wavelet scales L of Eq. (6) (plus the
# scaling function), k=128, 3 seeds (21 runs). The paper (FAUST_r): flat beyond L=5.
#   python train.py -m sweep=L_study [data=faust_r]
defaults:
  - _base
  - _self_
hydra:
  sweep:
    dir: multirun/L_study/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      data: humans
      fmap: wavelet
      fmap.n_scales: 1,2,3,4,5,6,7
      seed: 0,1,2
