# AdamW (decoupled weight decay), torch's defaults; not tuned for RFMNet (optim=adamw).
name: adamw
lr: 1.0e-3
weight_decay: 1.0e-2
