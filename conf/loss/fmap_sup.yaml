# Supervised || C - C_gt ||^2 (GeomFMNet), Table 6.
name: fmap_sup
w_orth: 0.0
w_bij: 0.0
w_lap: 0.0
w_desc: 0.0
w_sup: 0.0              # + w_sup * ||C - C_gt||^2 (fmap_sup's term; needs ground truth)
