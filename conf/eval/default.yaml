defaults:
  - /schema/eval/eval@_here_
  - _self_
