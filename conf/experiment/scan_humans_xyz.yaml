# @package _global_
# A model for scans (issue 15): DiffusionNet on xyz coordinates instead of HKS, trained on the
# embedded humans with every cloud twin made as the scan benchmark makes a scan (missing geodesic
# patches, points at the mesh's density, noise of 0.5 % of the bounding-box diagonal;
# data.cloud_scan), so that holes and noise are seen in training. HKS depends on the whole
# shape's spectrum, which a scan's missing patches change away from the patches too; xyz is
# local. xyz is not rotation invariant: use it on shapes in the training bodies' frame (z up), as
# the embedded scans are. Choose its checkpoint on the validation scans
# (python eval.py ckpt_path=... data=humans_scan data.test_split=list:data/HUMANS_scan/val.txt).
# What it scores: docs/results, "Scans: DiffusionNet on xyz trained with scan-like twins"; a
# control without data.cloud_scan (clean twins) scored as well on the scans: the input matters.
defaults:
  - override /data: humans

backbone:
  input_features: xyz
data:
  cloud_augment: 0.5
  cloud_scan: true
