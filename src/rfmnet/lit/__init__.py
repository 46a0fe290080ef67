"""The Lightning side: ``RFMNetModule`` and what a training or evaluation run needs around it.

Optimizers, the non-finite guard, resumable runs, atomic checkpoint writes, the CSV logger,
prediction from a checkpoint and test-time adaptation.
"""
