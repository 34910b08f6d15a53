# @package _global_
# The thesis' results chapter (Fig. 4.7, 4.8, 5.1): five controllers x ID 4, 6 x the learned
# person and held-out synthetic people, the DDQN agent over three training seeds (trained on
# demand into the cache).      python -m comanip.evaluate experiment=thesis_comparison
defaults:
  - override /agent: ddqn
eval:
  controllers: [fixed_min, fixed_nom, fixed_max, ann, ddqn]
  ids: [4, 6]
  humans: [cvae, heldout]
  train_seeds: [0, 1, 2]
  episodes: 200
  traces: false
