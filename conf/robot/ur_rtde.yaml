# A UR arm through ur_rtde: python -m comanip.deploy robot=ur_rtde robot.host=IP sensor=netft sensor.host=IP
defaults:
  - /schema/robot/ur_rtde@_here_
  - _self_
