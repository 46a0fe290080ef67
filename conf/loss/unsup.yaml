# Eq. (7): || Phi_M - P Phi_N C_w^T ||^2 (mean, as in the authors' code), plus optional
# SURFMNet-style structural penalties.
name: unsup
w_orth: 0.0
w_bij: 0.0
w_lap: 0.0
w_desc: 0.0
w_sup: 0.0              # + w_sup * ||C - C_gt||^2 (fmap_sup's term; needs ground truth)
