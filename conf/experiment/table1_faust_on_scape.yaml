# @package _global_
# Table 1, F on S: train on FAUST_r, test on the SCAPE_r test split. Paper: 1.4.
defaults:
  - override /data: faust_r
data:
  test_name: SCAPE_r
  test_split: last:20
