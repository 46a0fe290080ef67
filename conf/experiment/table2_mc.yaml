# @package _global_
# Table 2, column "mc": train on the original meshes, test on marching-cubes meshes. Paper: 2.2.
# On the embedded humans (the default data) the variants are sibling folders that hold the test
# split; the real benchmark: docs/reproducing.md (data.name, data.test_name).
data:
  test_name: HUMANS_mc
  test_split: auto
