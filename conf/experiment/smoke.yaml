# @package _global_
# A few episodes, for a quick look that everything runs.
eval:
  episodes: 8
