# @package _global_
# Table 5, SHREC'16 holes: as table5_cuts. Paper: 3.6.
defaults:
  - override /data: shrec16_holes
  - override /backbone: resmlp
