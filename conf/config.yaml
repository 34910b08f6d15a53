# The one primary config shared by every command (collect, evaluate, train, ...).
defaults:
  - config_schema
  - plant: ur5_cart
  - task: fitts
  - panel: six_subjects
  - human: parametric
  - intent: none
  - schedule: sigmoid
  - env: decisions
  - agent: fixed_nom
  - safety: shield
  - faults: none
  - robot: sim
  - sensor: sim
  - eval: default
  - logger: csv
  - paths: default
  - source: synthetic
  - split: trials
  - experiment: null
  - lever: null  # the reward study's levers (conf/lever/), over the experiment
  - override hydra/launcher: comanip  # a sweep goes on past a failed job
  - _self_

id: 6
seed: 0

hydra:
  job:
    chdir: false
    config:
      override_dirname:
        # sweep folders are named by what varies; paths would nest folders, seed has its own
        exclude_keys: [seed, intent.checkpoint, human.checkpoint, agent.checkpoint, data.store,
                       reward.scalers, train.resume, paths.cache, logger.api_key]
  # comanip.unique: the folder itself, or FOLDER-2, -3, ... if another run made it first
  run:
    dir: ${comanip.unique:outputs/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  sweep:
    dir: ${comanip.unique:outputs/multirun/${hydra.job.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}}
    subdir: ${hydra.job.override_dirname}/seed=${seed}
