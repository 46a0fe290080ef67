# Partial benchmark on the embedded humans, holes: the same null shapes and poses as
# data=humans_cuts (see there), each partial shape with 3-6 geodesic discs removed (1-4 % of
# the area each; one connected piece left), <root>/HUMANS_holes/off/sSS_pPP_cK.off, with the
# same training and validation splits:
#   python train.py experiment=partial_humans_holes
#   python eval.py ckpt_path=pretrained data=humans_holes
defaults:
  - _base
name: ${.humans.base}_holes
full_name: ${.humans.base}_null
pairs: partial
train_split: file          # train.txt: the training subjects' partial shapes (val.txt, test.txt)
generate: humans
humans:                    # the generator settings of data=humans, plus the partial benchmark
  base: HUMANS
  vertices: null
  variants: true
  partial: true
