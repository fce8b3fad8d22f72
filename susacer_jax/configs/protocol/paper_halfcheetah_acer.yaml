# ACER on paper_halfcheetah: the SusACER settings with E_0 = 1 (a new action every step).
defaults:
  - paper_halfcheetah_susacer
  - _self_
e0: 1.0
te: 0
