# @package _global_
# Table 2, column "orig": train on the original meshes, test on the original test meshes. Paper:
# 0.6. On the embedded humans (the default data) the variants are sibling folders that hold the
# test split; the real benchmark: docs/reproducing.md (data.name, data.test_name).
data:
  test_name: ${data.name}
  test_split: auto
