# The ANN intent estimator of thesis Table 3.1; checkpoint=auto fits it on demand (cached).
defaults:
  - /schema/intent/ann@_here_
  - _self_
