# @package _global_
# The fast training path (docs/performance.md): 1024 episodes at once, 1024 updates per batch
# (0.021 updates per decision, half the default's), bf16 autocast of the updates. About 3x
# faster at thesis scale on 2 cores (354 s vs 1,047 s), but in our first seeds it parked less
# often (1 of 3 seeds vs every seed of the defaults), so it is not the default yet.
#     python -m comanip.train experiment=fast_training id=6
defaults:
  - override /agent: ddqn
agent:
  envs: 1024
  updates_per_batch: 1024
  precision: bf16
