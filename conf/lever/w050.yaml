# @package _global_
# Less weight on effort in the reward than the thesis' w = 0.65; the reported costs stay at
# the thesis' w (eval.w), so this lever is scored on the same primary cost as the others.
reward:
  w: 0.5
eval:
  w: 0.65
