# 75/25 by trial (as in the thesis): no trial's samples on both sides.
defaults:
  - /schema/split/split@_here_
  - _self_
kind: trials
