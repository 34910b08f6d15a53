# The robot's velocity command saturates at 0.25 m/s (a slow or limited arm).
defaults:
  - /schema/faults/faults@_here_
  - _self_
v_saturation: 0.25
