# Non-isometric benchmark: the test split is 2 adult and 2 child subjects (anny ages 4-11) in
# 3 poses, the validation split 1 adult and 2 children in 2 poses; the (1-shape) training split
# is not meant for training: evaluate a model trained on data=humans, e.g.
#   python eval.py ckpt_path=pretrained data=humans_kids
# Written by the same generator as `python -m rfmnet.data.humans --name HUMANS_kids --children 2
# --train-subjects 1 --train-poses 1 --test-poses 3 --val-poses 2 --no-variants --seed 1`.
# seed 1: bodies and poses are drawn per (seed, index), so with data=humans' seed 0 the test
# adults would be HUMANS training shapes (byte-identical) and the children child versions of
# training bodies in training poses.
defaults:
  - _base
name: HUMANS_kids
generate: humans
humans:
  vertices: null
  variants: false
  children: 2
  seed: 1                # not data=humans' seed: no body or pose shared with its training split
  n_train_subjects: 1
  n_train_poses: 1
  n_test_poses: 3
  n_val_poses: 2
