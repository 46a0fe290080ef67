# SCAPE_r: 71 remeshed poses of one person, first 51 train / last 20 test.
defaults:
  - _base
name: SCAPE_r
train_split: first:51
test_split: last:20
