# @package _global_
# Agents trained with the population: each episode the learned person or one of the training
# panel's people (human=population's cvae_weight, 0.5).
eval:
  train_human: population
