# ACER on paper_ant: the SusACER settings with E_0 = 1 (a new action every step).
defaults:
  - paper_ant_susacer
  - _self_
e0: 1.0
te: 0
