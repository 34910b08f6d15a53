# Fixed admittance scaling G_H = G_min (no learning).
defaults:
  - /schema/agent/fixed@_here_
  - _self_
gain: min
