# One env step = one agent decision = decision_ticks control ticks.
defaults:
  - /schema/env/env@_here_
  - _self_
