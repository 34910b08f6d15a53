# Twelve synthetic subjects (ours; the thesis recorded six): enough people for the learned
# person's between-subject spread to be measured (docs/results.md, "Subject identity").
defaults:
  - /schema/panel/panel@_here_
  - _self_
n_subjects: 12
