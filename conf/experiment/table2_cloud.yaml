# @package _global_
# Table 2, column "cloud": train on the original meshes, test on point clouds (no faces). Paper:
# 1.9. On the embedded humans (the default data) the variants are sibling folders that hold the
# test split; the real benchmark: docs/reproducing.md (data.name, data.test_name).
data:
  test_name: HUMANS_cloud
  test_split: auto
