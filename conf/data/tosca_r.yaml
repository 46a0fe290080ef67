# TOSCA_r: humans and animals; pairs only within a category (cat0-cat1, david0-david5, ...).
defaults:
  - _base
name: TOSCA_r
pairs: category
train_split: auto
test_split: auto
test_in_train: true        # the paper's protocol: unsupervised training on all 76 shapes
