# ANN + DDQN (thesis Table 3.2), trained against the learned person (C-VAE).
defaults:
  - /schema/agent/ddqn@_here_
  - override /intent@_global_.intent: ann
  - override /human@_global_.human: cvae
  - _self_
