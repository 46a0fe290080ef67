# Scan-like benchmark on the embedded humans (the partial benchmark's layout, ground truth on the
# null shapes): each test subject's full shape in its first test pose
# (<root>/HUMANS_scan_null/off/sSS.off, the same mesh as HUMANS_null/off/sSS.off) against every
# other test pose of that subject as a 3D scanner would give it (<root>/HUMANS_scan/off/
# sSS_pPP_cK.off, 2 copies per pose: 32 scans): a point cloud of ~5,000 points sampled on the
# surface (not at the mesh's vertices), 2-4 missing geodesic patches (5-14 % of the area) and
# Gaussian noise of 0.5 % of the bounding-box diagonal (rfmnet.data.humans.ScanConfig); the .vts
# lists one 1-based null-shape vertex per point, exact through its sample point's template face
# and barycentric coordinates. The validation subjects get the same in their poses (val.txt:
# scans to choose a checkpoint or a setting on; ScanConfig.val_copies). No training split:
# evaluate a model trained on data=humans, e.g.
#   python eval.py ckpt_path=pretrained marginals=area data=humans_scan
# and the same pairs with the clean mesh in place of each scan: data=humans_scan_ref. Generated on
# first use beside data/HUMANS (which is generated too if absent), or by
#   python -m rfmnet.data.humans --scan
# (other strengths: --scan-points, --scan-noise, --scan-holes; or data.humans.scan={noise: 0.01}
# with another data.humans.base).
defaults:
  - _base
name: ${.humans.base}_scan
full_name: ${.humans.base}_scan_null
pairs: partial
train_split: file          # the folder holds test and validation shapes only: training on it is an error
generate: humans
humans:                    # the generator settings of data=humans, plus the scan benchmark
  base: HUMANS             # the dataset whose test split is scanned (its folders: HUMANS_*)
  vertices: null
  variants: true
  scan: true               # true: the defaults of ScanConfig; or a dict of its fields
