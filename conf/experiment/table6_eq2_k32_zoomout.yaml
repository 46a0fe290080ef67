# @package _global_
# Table 6, Eq. (2) k=32 + ZoomOut 32...128 at test time. Paper: 2.0.
defaults:
  - table6_eq2_k32
  - _self_
refine: zoomout
zoomout:
  k_start: 32
  step: 1
