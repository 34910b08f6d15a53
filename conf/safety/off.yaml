# No shield: the controller's gain goes straight to the plant (for ablations only).
defaults:
  - /schema/safety/safety@_here_
  - _self_
enabled: false
