# ACER on Brax ant: SusACER's tuned ant settings, so that algo=acer is the same run without the sustain.
defaults:
  - ant_susacer
  - _self_
