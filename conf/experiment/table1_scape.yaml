# @package _global_
# Table 1, SCAPE_r: train and test on remeshed SCAPE (first 51 / last 20). Paper: 1.2.
defaults:
  - override /data: scape_r
