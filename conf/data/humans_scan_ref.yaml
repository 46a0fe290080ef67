# The reference of data=humans_scan: the same pairs (the same names, the same null shapes in
# <root>/HUMANS_scan_null), each scan replaced by the clean mesh of its pose
# (<root>/HUMANS_scan_ref/off/sSS_pPP_cK.off = HUMANS/off/sSS_pPP.off byte for byte), with the
# ground truth of every vertex on the null shape. scan error / this error is what the point
# clouds, their noise and their missing patches cost together:
#   python eval.py ckpt_path=pretrained marginals=area data=humans_scan_ref
# Written by the same generator step as data=humans_scan (python -m rfmnet.data.humans --scan).
defaults:
  - humans_scan
  - _self_
name: ${.humans.base}_scan_ref
