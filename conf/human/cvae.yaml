# The learned person: a C-VAE fitted on the fixed-gain trials (checkpoint=auto fits on demand).
defaults:
  - /schema/human/cvae@_here_
  - _self_
