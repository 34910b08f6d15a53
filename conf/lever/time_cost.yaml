# @package _global_
# Ours: a cost per chunk before the episode ends (about a third of a moving chunk's cost), so
# an unparked cart is no longer nearly free; in the reward only.
reward:
  time_cost: 0.05
