# @package _global_
# The thesis' results chapter (Fig. 4.7, 4.8, 5.1): five controllers x ID 4, 6 x the learned
# person, held-out synthetic people and the population (each episode the learned person or a
# training-panel person), the DDQN agent over five training seeds (trained on
# demand into the cache) with the policy each training picked on its validation people
# (agent.select=best).      python -m comanip.evaluate experiment=thesis_comparison
# The agents train on the fast path (experiment=fast_training: 1024 episodes at once, 1024 bf16
# updates per batch), ~6 min each instead of ~17 at the defaults: ten agents fit in an hour.
defaults:
  - override /agent: ddqn
agent:
  envs: 1024
  updates_per_batch: 1024
  precision: auto  # bf16 where the CPU has it natively (AMX, AVX-512 BF16), else fp32
eval:
  controllers: [fixed_min, fixed_nom, fixed_max, ann, ddqn]
  ids: [4, 6]
  humans: [cvae, heldout, population]
  train_seeds: [0, 1, 2, 3, 4]
  episodes: 200
  traces: false
  train_jobs: 2  # two agents side by side, one torch thread each (2 cores)
  train_human: cvae  # the thesis trains its agents against the learned person
