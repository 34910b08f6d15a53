# The safety shield on (default): bounds, rate, passivity, sensor faults, velocity stop.
defaults:
  - /schema/safety/safety@_here_
  - _self_
