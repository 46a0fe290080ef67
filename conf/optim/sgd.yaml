# SGD with momentum; not tuned for RFMNet (optim=sgd).
name: sgd
lr: 1.0e-3
momentum: 0.9
weight_decay: 0.0
