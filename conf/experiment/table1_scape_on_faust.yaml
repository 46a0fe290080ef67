# @package _global_
# Table 1, S on F: train on SCAPE_r, test on the FAUST_r test split. Paper: 1.0.
defaults:
  - override /data: scape_r
data:
  test_name: FAUST_r
  test_split: last:20
