defaults:
  - /schema/logger/logger@_here_
  - _self_
kind: csv
