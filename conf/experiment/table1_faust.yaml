# @package _global_
# Table 1, FAUST_r: train and test on remeshed FAUST (first 80 / last 20). Paper: 1.0.
# Everything else is the default RFMNet: DiffusionNet (HKS) + Eq. (6) wavelet fmap + Eq. (7), k=128.
defaults:
  - override /data: faust_r
