# The thesis protocol on the synthetic panel: 6 subjects x 3 gains x 2 IDs x 20 reps = 720 trials.
defaults:
  - /schema/source/synthetic@_here_
  - _self_
