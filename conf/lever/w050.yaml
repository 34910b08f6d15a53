# @package _global_
# Less weight on effort than the thesis' w = 0.65 (reward and reported cost alike).
reward:
  w: 0.5
