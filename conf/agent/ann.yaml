# ANN-only controller: G_H from the intent-driven schedule, multiplier always 1.
defaults:
  - /schema/agent/ann@_here_
  - override /intent@_global_.intent: ann
  - _self_
