# @package _global_
# Agents trained with the training panel's synthetic people instead of the learned person.
eval:
  train_human: parametric
