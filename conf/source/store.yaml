# An existing trial store at data.store (e.g. to export it: export=DIR).
defaults:
  - /schema/source/store@_here_
  - _self_
