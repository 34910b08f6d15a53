# Integrate a * K_HII, bound by a sigmoid, map to [G_min, G_max] with I = 0 -> G_nom.
defaults:
  - /schema/schedule/schedule@_here_
  - _self_
