# Eq. (2): least-squares descriptor preservation (optionally Laplacian-commutativity regularized).
# Eq. (2) gives no soft map P, so Eq. (7) (loss=unsup) cannot train it; like the paper (Tables 6
# and 7) it trains with the supervised ||C - C_gt||^2 unless loss= is given on the command line
# or in an experiment file. (Works because train.yaml lists loss before fmap.)
defaults:
  - override /loss@_global_.loss: fmap_sup
name: lstsq
lambda_reg: 0.0
