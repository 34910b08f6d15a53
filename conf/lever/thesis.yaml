# @package _global_
# The reward study's baseline: the thesis' reward (w = 0.65), agents trained with the learned
# person.
