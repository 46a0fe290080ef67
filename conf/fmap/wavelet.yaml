# Eq. (6): Sinkhorn soft map -> Eq. (4) -> multiscale Meyer-wavelet filtering (RFMNet).
name: wavelet
sigma: 0.1
n_iter: 10
n_scales: 5            # L wavelets (+ 1 scaling function)
include_scaling: true
mode: dense           # dense | lean (no iterates stored) | online (P never materialized, 20K+)
marginals: uniform     # uniform (the authors') | area: vertices weighted by area (refined meshes, uneven clouds)
