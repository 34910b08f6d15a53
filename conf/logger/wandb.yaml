# Offline automatically when no WANDB_API_KEY is set.
defaults:
  - /schema/logger/wandb@_here_
  - _self_
