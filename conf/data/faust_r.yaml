# FAUST_r: 100 remeshed humans, first 80 train / last 20 test (380 ordered test pairs).
defaults:
  - _base
name: FAUST_r
train_split: first:80
test_split: last:20
