defaults:
  - /schema/logger/tensorboard@_here_
  - _self_
