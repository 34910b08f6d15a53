# Offline automatically when no WANDB_API_KEY is set.
defaults:
  - /schema/logger/logger@_here_
  - _self_
kind: wandb
