# No faults (default).
defaults:
  - /schema/faults/faults@_here_
  - _self_
