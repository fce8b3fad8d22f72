# ACER on Brax hopper: SusACER's tuned hopper settings, so that algo=acer is the same run without the sustain.
defaults:
  - hopper_susacer
  - _self_
