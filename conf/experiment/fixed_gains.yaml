# @package _global_
# The thesis' fixed-gain conditions at both IDs: python -m comanip.evaluate -m experiment=fixed_gains
defaults:
  - override /agent: fixed_nom
eval:
  episodes: 120
hydra:
  sweeper:
    params:
      agent: fixed_min,fixed_nom,fixed_max
      id: 4,6
