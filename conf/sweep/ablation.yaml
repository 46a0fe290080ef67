# @package _global_
# Table 7 ablation: feature extractor x fmap block x loss, one Table-7 experiment file per row,
# 3 seeds (18 runs). Embedded humans by default; the paper's setting (train FAUST_r, test FAUST_r
# and SCAPE_r):
#   python train.py -m sweep=ablation data=faust_r trainer=gpu
#   python -m rfmnet.report multirun/ablation/<time> --evaluate data.test_name=SCAPE_r \
#       data.test_split=last:20
defaults:
  - _base
  - _self_
hydra:
  sweep:
    dir: multirun/ablation/${now:%Y-%m-%d_%H-%M-%S}
  sweeper:
    params:
      data: humans
      experiment: >-
        table7_shot_lstsq_sup, table7_shot_wavelet_sup, table7_shot_wavelet_unsup,
        table7_dn_lstsq_sup, table7_dn_wavelet_sup, table7_dn_wavelet_unsup
      seed: 0,1,2
