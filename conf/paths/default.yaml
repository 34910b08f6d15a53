# Artifact cache (stores, checkpoints); COMANIP_CACHE overrides.
defaults:
  - /schema/paths/paths@_here_
  - _self_
