# ACER on paper_walker2d: the SusACER settings with E_0 = 1 (a new action every step).
defaults:
  - paper_walker2d_susacer
  - _self_
e0: 1.0
te: 0
