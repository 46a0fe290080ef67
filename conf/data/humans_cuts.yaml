# Partial benchmark on the embedded humans, cuts (SHREC'16 layout, ground truth on the null
# shapes): each test subject's null shape (its first test pose, <root>/HUMANS_null/off/sSS.off)
# against every other test pose of that subject cut by 1-2 random planes (40-90 % of the area
# kept, <root>/HUMANS_cuts/off/sSS_pPP_cK.off; the .vts lists one 1-based null-shape vertex per
# partial vertex). The training and validation subjects get the same in their own poses
# (train.txt, val.txt: null shape in the split's first pose, one partial shape per other pose),
# so the partial path trains and selects on it (conf/experiment/partial_humans_cuts.yaml):
#   python train.py experiment=partial_humans_cuts
# and a model trained on whole bodies (data=humans) is evaluated on its test split:
#   python eval.py ckpt_path=pretrained data=humans_cuts
# The input features are the backbone's (a checkpoint's own: DiffusionNet on HKS by default;
# SHOT for backbone=resmlp). Generated on first use beside data/HUMANS (which is generated too if
# absent), by the same generator as `python -m rfmnet.data.humans --partial`.
defaults:
  - _base
name: ${.humans.base}_cuts
full_name: ${.humans.base}_null
pairs: partial
train_split: file          # train.txt: the training subjects' partial shapes (val.txt, test.txt)
generate: humans
humans:                    # the generator settings of data=humans, plus the partial benchmark
  base: HUMANS             # the dataset whose test split is cut (its folders: HUMANS_*)
  vertices: null
  variants: true
  partial: true
