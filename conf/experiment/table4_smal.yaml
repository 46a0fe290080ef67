# @package _global_
# Table 4, SMAL_r (non-isometric animals, 32 train / 17 test): Eq. (4) soft-map fmap, no
# wavelets (they impose near-isometry). Paper: 3.0.
defaults:
  - override /data: smal_r
  - override /fmap: ot
