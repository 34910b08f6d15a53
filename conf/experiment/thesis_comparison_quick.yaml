# @package _global_
# The same outputs as thesis_comparison in minutes from a fresh cache (4 min on 2 cores with
# three seeds; not re-measured at five): a short fit of the learned person and the estimator,
# 256 training episodes per agent, fewer episodes per cell. A look at the pipeline, not at
# the numbers.
#     python -m comanip.evaluate experiment=thesis_comparison_quick
defaults:
  - thesis_comparison
agent:
  episodes: 256
  envs: 128
  updates_per_batch: 32
train:
  final_eval_episodes: 64
human:
  epochs: 3
  rollout_epochs: 1
intent:
  epochs: 25
eval:
  episodes: 48
