defaults:
  - /schema/logger/none@_here_
  - _self_
