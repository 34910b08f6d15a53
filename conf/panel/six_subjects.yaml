# Six synthetic subjects; change panel.seed for other people.
defaults:
  - /schema/panel/panel@_here_
  - _self_
