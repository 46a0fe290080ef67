# @package _global_
# Table 2, column "iso8k": train on the original meshes, test on an isotropic remeshing (8K
# vertices). Not in the paper (embedded data only). On the embedded humans (the default data) the
# variants are sibling folders that hold the test split; the real benchmark: docs/reproducing.md
# (data.name, data.test_name).
data:
  test_name: HUMANS_iso8k
  test_split: auto
