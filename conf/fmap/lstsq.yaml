# Eq. (2): least-squares descriptor preservation (optionally Laplacian-commutativity regularized).
name: lstsq
lambda_reg: 0.0
