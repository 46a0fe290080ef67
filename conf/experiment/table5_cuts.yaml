# @package _global_
# Table 5, SHREC'16 cuts: SHOT (352) + 7 residual MLP blocks instead of DiffusionNet; partial
# pairs (data.pairs=partial) keep k_N=128 on the full shape and k_M = max{i : λ^M_i <= λ^N_128}
# on the partial one (rectangular C). Eq. (6) + Eq. (7) as in RFMNet. Paper: 1.7.
defaults:
  - override /data: shrec16_cuts
  - override /backbone: resmlp
