# The person of the thesis' protocol: one average person (no subject identity) fitted on the
# fixed-gain trials (and the recovery trials), its closed loop replaying the recorded gains.
# The default learned person until session 19; the reward study's learned-person levers were
# trained with it (docs/results.md). Its key is the one it was cached under.
defaults:
  - cvae
  - _self_

subject_dim: 0
subject_init: 0.1
adaptive_trials: 0
rollout_gain: replay
rollout_force_weight: 0.3
rollout_roughness_weight: 0.0
