# @package _global_
# Controllers under increasing sensor faults (the moderate preset scaled by its level), with
# a figure of cost and success against the level.
#     python -m comanip.evaluate experiment=robustness
defaults:
  - override /agent: ddqn
  - override /faults: moderate
eval:
  controllers: [fixed_nom, ann, ddqn]
  ids: [4]
  humans: [heldout]
  fault_levels: [0, 1, 2, 4, 8, 16, 32]
  train_seeds: [0]
  episodes: 100
  traces: false
