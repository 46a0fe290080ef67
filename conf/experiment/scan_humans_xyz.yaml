# @package _global_
# The model for scans and partial shapes (issue 15), shipped as ckpt_path=pretrained_scan:
# DiffusionNet on xyz coordinates instead of HKS, trained on the embedded humans with each shape
# of a pair swapped with probability 0.5 for a point cloud resampled from it. HKS depends on the
# whole shape's spectrum, which a scan's missing patches change away from the patches too; xyz is
# local. Scan-like twins (data.cloud_scan=true: holes and noise in training) scored no better on
# the scans than these clean ones, and worse on validation, so they are not used.
# xyz is not rotation invariant: use it on shapes in the training bodies' frame (z up, facing -y),
# as the embedded scans are (match.py up=y turns bodies standing along y); random turns in
# training (data.rotate_augment=z) did not make it robust to a turned scan. Choose its
# checkpoint on the validation scans
# (python eval.py ckpt_path=... data=humans_scan data.test_split=list:data/HUMANS_scan/val.txt).
# What it scores: docs/results/notes/2026-12-24-scans.md ("Scans: DiffusionNet on xyz") and
# docs/results/notes/2026-12-24-scans-orientation.md ("Scans: orientation").
defaults:
  - override /data: humans

backbone:
  input_features: xyz
data:
  cloud_augment: 0.5
