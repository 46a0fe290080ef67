# SHREC'16 partial correspondence, holes (see shrec16_cuts.yaml for the layout).
defaults:
  - _base
name: SHREC16_holes
full_name: SHREC16_null
pairs: partial
feature: shot
preprocess:
  components: keep
  shot: true
