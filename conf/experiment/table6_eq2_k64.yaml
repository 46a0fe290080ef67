# @package _global_
# Table 6, Eq. (2) k=64 (as table6_eq2_k32). Paper: 3.1.
defaults:
  - table6_eq2_k32
  - _self_
k: 64
