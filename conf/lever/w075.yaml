# @package _global_
# More weight on effort than the thesis' w = 0.65 (reward and reported cost alike).
reward:
  w: 0.75
