# The simulated person's force.
defaults:
  - /schema/sensor/sim@_here_
  - _self_
