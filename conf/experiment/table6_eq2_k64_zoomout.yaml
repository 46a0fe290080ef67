# @package _global_
# Table 6, Eq. (2) k=64 + ZoomOut 64...128 at test time. Paper: 2.1.
defaults:
  - table6_eq2_k64
  - _self_
refine: zoomout
zoomout:
  k_start: 64
  step: 1
