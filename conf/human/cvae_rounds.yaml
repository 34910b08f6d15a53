# The spread person (cvae_spread) given one round after its search: the decoder fine-tuned in
# closed loop where the search put the subjects (their vectors and offsets frozen), at a
# roughness weight of 0.3, then the search continued at the preset's spread weight and once
# more at 100. The round flattens how the subjects trade effort for speed, so the search can
# place them as far apart as the panel's; at the fit's roughness weight of 1 the force gets
# rougher than the data's under the estimator's gains (docs/results.md, sessions 33-34).
defaults:
  - cvae_spread
  - _self_

identity_rounds: 1
identity_round_roughness_weight: 0.3
identity_round_spread_weight: 100.0
