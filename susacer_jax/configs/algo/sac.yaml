# SAC: SusSAC with E_0 = 1 (a fresh policy draw every step): twin Q critics with Polyak targets, tanh-squashed
# Gaussian actor, automatic entropy temperature. Same defaults as sussac.yaml.
defaults:
  - sussac
  - _self_
name: sac
e0: 1.0
te: 0
