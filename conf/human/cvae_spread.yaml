# The default learned person with its subjects' spread searched after the fit: each subject's
# vector and latent offset moved (30 steps, the decoder frozen) so that its simulated means at
# the fixed gains differ from the panel's as that subject's own do, with the subjects' spread
# per cell pulled towards the panel's (identity_spread_weight). docs/models.md has the search;
# docs/results.md what it reached (sessions 28-30). A key of its own: agents trained with the
# default person keep theirs.
defaults:
  - cvae
  - _self_

identity_steps: 30
identity_target: spread
identity_adaptive: false
identity_latent: true
identity_spread_weight: 30.0
