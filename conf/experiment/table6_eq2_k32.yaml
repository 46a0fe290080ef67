# @package _global_
# Table 6, Eq. (2) k=32: least-squares fmap, supervised ||C - C_gt||^2, SCAPE_r. Paper: 2.7.
# The shapes keep 128 eigenpairs (data.k) so the +ZoomOut row trains the very same network and
# refines 32 -> 128 at test time only.
defaults:
  - override /data: scape_r
  - override /fmap: lstsq
  - override /loss: fmap_sup
k: 32
data:
  k: 128
  preprocess:
    k: 128
