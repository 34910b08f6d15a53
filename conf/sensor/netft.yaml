# ATI Net F/T over RDT/UDP.
defaults:
  - /schema/sensor/netft@_here_
  - _self_
