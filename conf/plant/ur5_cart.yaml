# UR5 moving a 26 kg cart on a rail under admittance control (thesis ch. 2-3, DESIGN.md 3).
defaults:
  - /schema/plant/plant@_here_
  - _self_
