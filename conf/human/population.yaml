# A population to train on: each episode the learned person (C-VAE, with probability
# cvae_weight) or one of the training panel's synthetic people.
defaults:
  - /schema/human/population@_here_
  - _self_
