# Leave one subject out (split.holdout_subject).
defaults:
  - /schema/split/split@_here_
  - _self_
kind: subject
