# SHREC'16 partial correspondence, cuts: each partial shape against its full ("null") shape.
# Layout: <root>/SHREC16_cuts/{off,corres}, <root>/SHREC16_null/off; the .vts of a partial shape
# lists one 1-based full-shape vertex per partial vertex. SHOT + residual MLP backbone.
defaults:
  - _base
name: SHREC16_cuts
full_name: SHREC16_null
pairs: partial
feature: shot
preprocess:
  components: keep
  shot: true
