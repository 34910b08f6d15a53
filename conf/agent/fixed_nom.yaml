# Fixed admittance scaling G_H = G_nom (no learning).
defaults:
  - /schema/agent/fixed@_here_
  - _self_
gain: nom
