# SMAL_r: animals; split by the dataset's list files (paper: 32 train / 17 test).
defaults:
  - _base
name: SMAL_r
train_split: file
test_split: file
