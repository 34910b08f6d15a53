# No intent estimator: K_HII = 0, so an adaptive schedule holds G_nom.
defaults:
  - /schema/intent/none@_here_
  - _self_
