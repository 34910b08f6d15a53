# UR5 moving a 26 kg cart on a rail under admittance control (thesis ch. 2-3; the robot loop: docs/models.md).
defaults:
  - /schema/plant/plant@_here_
  - _self_
