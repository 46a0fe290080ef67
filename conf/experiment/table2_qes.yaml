# @package _global_
# Table 2, column "qes": train on the original meshes, test on refinement + quadric-error
# simplification. Paper: 0.9. On the embedded humans (the default data) the variants are sibling
# folders that hold the test split; the real benchmark: docs/reproducing.md (data.name,
# data.test_name).
data:
  test_name: HUMANS_qes
  test_split: auto
