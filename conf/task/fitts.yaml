# Reach D and park: W = D / (2^id - 1); success after hold_time in the zone.
defaults:
  - /schema/task/task@_here_
  - _self_
