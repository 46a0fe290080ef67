# DiffusionNet (Sharp et al. 2022) with the RFMNet defaults (SPEC "Training defaults").
name: diffusionnet
input_features: hks        # hks | wks | xyz
out_channels: 256
width: 128
n_blocks: 4
mlp_hidden: [128, 128]
dropout: 0.5
with_gradient_features: true
with_gradient_rotations: true
