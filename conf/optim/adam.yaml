name: adam
lr: 1.0e-3
weight_decay: 0.0
schedule: null           # null: a constant rate (the paper) | cosine: down to final_lr_ratio x lr
schedule_steps: null     # the cosine's length in optimizer steps (null: trainer.max_steps)
final_lr_ratio: 0.01
