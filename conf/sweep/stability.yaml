# @package _global_
# Fig. 10-11 and Table 6: Eq. (2) (least squares) against Eq. (6) (wavelet-filtered soft map), both
# with the supervised ||C - C_gt||^2 loss, at k in {32, 64, 128}, 3 seeds (18 runs). Fig. 10: the
# training loss averaged per 50 iterations (Eq. (2) breaks down at large k: non-finite steps are
# skipped and counted in train/skipped_steps); Fig. 11: the validation error against iterations
# (a point every trainer.val_check_interval steps). The paper trains on SCAPE_r:
#   python train.py -m sweep=stability data=scape_r trainer.val_check_interval=100
defaults:
  - _base
  - _self_
hydra:
  sweep:
    dir: multirun/stability/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      data: humans
      loss: fmap_sup
      fmap: lstsq,wavelet
      k: 32,64,128
      seed: 0,1,2
