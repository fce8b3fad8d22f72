# ACER: SusACER with E_0 = 1 (a new action at every step).
defaults:
  - susacer
  - _self_
name: acer
e0: 1.0
te: 0
