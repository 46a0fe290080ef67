# Eq. (3)+(4): Sinkhorn soft map -> C = Phi_M^T A_M P Phi_N (no wavelets; SMAL_r, Table 4).
name: ot
sigma: 0.1
n_iter: 10
mode: dense           # dense | lean (no iterates stored) | online (P never materialized, 20K+)
marginals: uniform     # uniform (the authors') | area: vertices weighted by area (refined meshes, uneven clouds)
