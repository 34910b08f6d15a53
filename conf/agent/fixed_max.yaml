# Fixed admittance scaling G_H = G_max (no learning).
defaults:
  - /schema/agent/fixed@_here_
  - _self_
gain: max
