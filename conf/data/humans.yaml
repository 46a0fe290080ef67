# Embedded default: human bodies generated from the anny body model (`make data`), with exact
# ground truth; test subjects and poses are disjoint from the training ones.
defaults:
  - _base
name: HUMANS
generate: humans
