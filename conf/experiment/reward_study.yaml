# @package _global_
# The reward study: one comparison of ANN+DDQN against ANN-only on held-out people at both
# IDs (five training seeds each, validation-selected policies) per lever of conf/lever/, on the
# validation people (for choosing) and the held-out people (for reporting).
#     python -m comanip.evaluate experiment=reward_study
#     python -m comanip.report sweep_dir=outputs/multirun/evaluate/DAY/TIME
# One lever:  python -m comanip.evaluate experiment=reward_study hydra.mode=RUN lever=unparked
# The thesis lever's agents are thesis_comparison's (the same cache entries).
# With the thesis' fixed-gain person (the study's session-16 rows): add human=cvae_fixed_gain.
defaults:
  - thesis_comparison
eval:
  controllers: [ann, ddqn]
  humans: [heldout, validation]
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      lever: thesis,time_cost,unparked,w050,w075,parametric,population
