# @package _global_
# Table 7 ablation, row Feat.Extr.=No / Comp.Fun.M.=Yes / Loss=Yes.
# Paper, F on F / F on S: 1.28 / 3.41.
# Baseline parts ("No"): SHOT + residual MLP (FMNet's extractor), Eq. (2), supervised
# ||C - C_gt||^2; ours ("Yes"): DiffusionNet (HKS), Eq. (6), unsupervised Eq. (7).
# Trains on FAUST_r; the F on S column: python -m rfmnet.report RUN_OR_SWEEP_DIR
# --evaluate data.test_name=SCAPE_r data.test_split=last:20 (docs/reproducing.md).
defaults:
  - override /data: faust_r
  - override /backbone: resmlp
