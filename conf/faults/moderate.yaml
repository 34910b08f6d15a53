# A worn sensor on a busy network: noise, a per-episode bias, 2 ticks of delay, 5 % drops.
# faults.level scales every magnitude (0 = none, 2 = twice as bad, ...).
defaults:
  - /schema/faults/faults@_here_
  - _self_
force_noise: 2.0
force_bias: 3.0
delay: 2
drop: 0.05
velocity_noise: 0.005
