# The learned person: a C-VAE with a vector per subject, fitted on the fixed-gain, recovery and
# adaptive-gain trials (checkpoint=auto fits on demand; docs/models.md has the thesis' person).
defaults:
  - /schema/human/cvae@_here_
  - _self_
