# SHOT (352) -> 7 residual MLP blocks, for partial shapes (SHREC'16, Table 5).
name: resmlp
input_features: shot
out_channels: 352
width: 352
n_blocks: 7
dropout: 0.0
