# Recorded trials: source.path=DIR holding manifest.csv and one CSV per trial.
defaults:
  - /schema/source/csv@_here_
  - _self_
