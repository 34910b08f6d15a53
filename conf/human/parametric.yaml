# The synthetic subject panel (parameters in the panel group).
defaults:
  - /schema/human/parametric@_here_
  - _self_
