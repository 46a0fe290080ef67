# @package _global_
# Table 2, column "dense": train on the original meshes, test on meshes refined in random regions.
# Paper: 0.7. On the embedded humans (the default data) the variants are sibling folders that hold
# the test split; the real benchmark: docs/reproducing.md (data.name, data.test_name).
data:
  test_name: HUMANS_dense
  test_split: auto
