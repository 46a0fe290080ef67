# @package _global_
# The partial path of Table 5 (SHOT (352) + 7 residual MLP blocks; partial pairs keep k_N = 128
# on the full shape and k_M = max{i : λ^M_i <= λ^N_128} on the partial one) on the embedded
# SHREC'16-like benchmark, planar cuts: trained on the training subjects' partial shapes against their
# null shapes, the checkpoint chosen on the validation subjects', tested on the test subjects'
# (python -m rfmnet.data.humans --partial writes all three; data=humans_cuts).
defaults:
  - override /data: humans_cuts
  - override /backbone: resmlp
