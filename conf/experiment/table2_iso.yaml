# @package _global_
# Table 2, column "iso": train on the original meshes, test on an isotropic remeshing (2K
# vertices). Paper: 0.8. On the embedded humans (the default data) the variants are sibling
# folders that hold the test split; the real benchmark: docs/reproducing.md (data.name,
# data.test_name).
data:
  test_name: HUMANS_iso2k
  test_split: auto
