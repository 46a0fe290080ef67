# The population a zero-shot model for people trains on: 16 training bodies (12 adults aged
# 18-80 and 4 children aged 4-11) in 22 poses, the 15 standard pose families and the 7 postures
# people are scanned in (hands on hips or head, arms crossed, crouching, touching the toes, a raised
# knee, a twisted torso), 352 training shapes; validation and test subjects of their own (one
# child each) in poses of their own. Everything is synthetic: a model trained on it may be shipped.
#   python train.py data=humans_people
# Written by the same generator as `python -m rfmnet.data.humans --name HUMANS_people --poses
# scanned --train-subjects 16 --train-children 4 --train-poses 22 --children 1 --max-age 80
# --val-poses 4 --no-variants --seed 2`.
# seed 2: no body or pose shared with data=humans (seed 0) or data=humans_kids (seed 1).
defaults:
  - _base
name: HUMANS_people
generate: humans
humans:
  vertices: null
  variants: false
  poses: scanned
  seed: 2
  n_train_subjects: 16
  train_children: 4
  n_train_poses: 22
  children: 1
  max_age: 80
  n_val_poses: 4
