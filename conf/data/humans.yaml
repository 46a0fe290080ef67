# Embedded default: human bodies generated from the anny body model (`make data`), with exact
# ground truth; test subjects and poses are disjoint from the training ones.
defaults:
  - _base
name: HUMANS
generate: humans
humans:                  # generator settings (a different folder name for each setting)
  vertices: null         # remeshing target; null: 5000 (e.g. name=HUMANS_2k vertices=2000)
  variants: true         # also write the re-discretized test sets of Table 2
