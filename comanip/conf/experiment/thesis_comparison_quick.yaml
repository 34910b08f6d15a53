# @package _global_
# The same outputs as thesis_comparison in about five minutes from a fresh cache: a shorter
# fit of the learned person and the estimator, 1000 training episodes per agent, fewer
# episodes per cell. For a look at the pipeline, not for the numbers.
#     python -m comanip.evaluate experiment=thesis_comparison_quick
defaults:
  - thesis_comparison
agent:
  episodes: 1000
  envs: 64
  updates_per_batch: 32
human:
  epochs: 6
  rollout_epochs: 1
intent:
  epochs: 25
eval:
  episodes: 48
