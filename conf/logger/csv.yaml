defaults:
  - /schema/logger/csv@_here_
  - _self_
