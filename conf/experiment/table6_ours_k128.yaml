# @package _global_
# Table 6, ours: Eq. (6) wavelet fmap at k=128 with the same supervised ||C - C_gt||^2 loss,
# SCAPE_r. Paper: 1.2.
defaults:
  - override /data: scape_r
  - override /loss: fmap_sup
