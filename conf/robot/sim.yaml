# The simulator in wall-clock time: the same loop as on the robot.
defaults:
  - /schema/robot/sim@_here_
  - _self_
