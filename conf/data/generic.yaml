# Any dataset in the community layout: data=generic data.root=PATH data.name=NAME
# Splits: train.txt / test.txt when present, else every shape.
defaults:
  - _base
name: ???
